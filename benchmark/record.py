"""A result record's construction: the inputs its numbers depend on, its training and dataset
documents, and the record itself as a typed object (vinebench.results reads, checks and writes
its document)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path, PurePath
from typing import TYPE_CHECKING

from vinebench import results
from vinebench.data.store import DatasetStore
from vinebench.eval.evaluate import Evaluation
from vinebench.eval.metrics import Summary
from vinebench.hashing import code_hash, config_hash
from vinebench.methods.base import DescriptorsByScan, Learned, Method
from vinebench.paths import portable_name
from vinebench.protocols.base import Protocol

if TYPE_CHECKING:
    from vinebench.registry import ResolvedMethod
    from vinebench.train.cells import SplitModel
    from vinebench.train.recipes import TrainingPlan


@dataclass(frozen=True)
class Inputs:
    """Everything a record's numbers depend on, as the record keeps it."""

    method: dict
    protocol: dict
    dataset: dict

    code_hash: str  # of the code that computes the descriptors (keys the cache, not the record)

    def cache_key(self, weights_hash: str | None = None) -> tuple[str, str, str, str]:
        """The descriptor cache's key, for the given weights (default: the record's)."""
        return (self.method["name"], self.method["config_hash"],
                weights_hash or self.method["weights_hash"], self.code_hash)


@dataclass(frozen=True)
class Trained:
    """The models a run without --weights uses: one per distinct training set of its splits."""

    plan: TrainingPlan
    models: list[SplitModel]

    @property
    def weights_hash(self) -> str:
        hashes = [m.model.sha256[:32] for m in self.models]
        return hashes[0] if len(hashes) == 1 else config_hash(hashes, 32)


def record_inputs(resolved: ResolvedMethod, protocol: Protocol, method: Method,
                  store: DatasetStore, trained: Trained | None = None) -> Inputs:
    """The inputs of a record of the resolved method, built as `method`, on `protocol`."""
    weights_hash = (trained.weights_hash if trained is not None else
                    (method.weights_hash if isinstance(method, Learned) else None) or "none")
    meta, config = resolved.meta, resolved.config
    return Inputs(
        method={"name": resolved.name, "variant": resolved.variant, "spec": resolved.spec,
                "family": meta.family, "kind": meta.kind, "dim": int(method.meta.dim),
                "similarity": method.meta.similarity, "params": meta.params, "config": config,
                "config_hash": config_hash(config), "weights_hash": weights_hash,
                **({"descriptors": method.source} if isinstance(method, DescriptorsByScan) else {})},
        protocol={"name": protocol.name, "kind": protocol.kind, "hash": protocol.hash(),
                  "config": protocol.config()},
        dataset=dataset_doc(store), code_hash=code_hash(method))


def dataset_doc(store: DatasetStore) -> dict:
    """A record's `dataset`: what identifies the store (its fingerprint), with no path of this
    machine: `store` is `<cache>/...` for a store under the cache folder, else the store folder's
    name, and each ingested run's `inputs` keep their file or folder names only."""
    return {"name": store.dataset, "fingerprint": store.fingerprint, "synthetic": store.synthetic,
            "store": portable_name(store.root),
            "source": without_input_paths(store.meta.get("source", {}))}


def without_input_paths(source: dict) -> dict:
    """A store's `source` with the `inputs` of each ingested run (the bags it was read from, by
    their paths on the machine that ingested them) cut to their names; a twin's ingest is under
    `ingest`."""
    def runs_named(doc: dict) -> dict:
        runs = doc.get("runs")
        if not isinstance(runs, dict):
            return doc
        return {**doc, "runs": {key: {**run, "inputs": [PurePath(str(p)).name for p in run["inputs"]]}
                                if isinstance(run, dict) and isinstance(run.get("inputs"), list)
                                else run for key, run in runs.items()}}

    if not isinstance(source, dict):
        return source
    out = runs_named(source)
    if isinstance(out.get("ingest"), dict):
        out = {**out, "ingest": runs_named(out["ingest"])}
    return out


def training_doc(trained: Trained | None, splits) -> dict | None:
    """A record's `training`: the recipe and plan, and every model with its cells, sha256 and
    folder inside the model store (`<cache folder>/models` or `--models`), never a machine's path."""
    if trained is None:
        return None
    from vinebench.train.trainer import clouds_seen, curve_of
    from vinebench.train.validation import RULE

    models = [{"cells": [splits[i].label for i in m.splits],
               "sha256": m.model.sha256, "key": m.model.key.digest,
               "split_hash": m.model.key.split_hash, "folder": m.model.key.folder,
               "train_seconds": m.model.record.get("train_seconds"),
               "curve": curve_of(m.model.record),
               "clouds_seen": clouds_seen(m.model.record.get("history") or []),
               **{k: m.model.record[k] for k in ("validation", "continued_from")
                  if k in m.model.record}}
              for m in trained.models]
    doc = {"recipe": trained.plan.recipe, "seed": trained.plan.seed,
           "plan": trained.plan.to_json(), "plan_hash": trained.plan.hash(),
           "clouds_seen": sum(m["clouds_seen"] for m in models),
           "validation": ({"scans": trained.plan.settings.validation, "rule": RULE}
                          if trained.plan.settings.validation else None),
           "models": models}
    if len(models) == 1:  # one model: its curve is the record's (several: each model's own)
        doc["curve"] = models[0]["curve"]
    return doc


@dataclass(frozen=True)
class Record:
    """A result record as a typed object (docs/records.md names each field). `to_json()` is the
    document vinebench.results writes, its keys in the order they are written; `from_json` reads a
    document back, the vineyard-aware fields (present when the run scored them) under `vineyard`;
    `save` and `load` go through vinebench.results, which validates a record and keeps its detail
    in the sidecar."""

    method: dict
    protocol: dict
    dataset: dict
    summary: Summary  # written as its fields, at the top level
    points_dropped_nonfinite: int
    splits: list
    prefixes: dict
    timings: dict
    provenance: dict
    training: dict | None = None
    vineyard: dict = field(default_factory=dict)
    schema_version: int = results.SCHEMA_VERSION

    def to_json(self) -> dict:
        doc = {} if self.training is None else {"training": self.training}
        doc["schema_version"] = self.schema_version
        for name in _FIELDS:
            doc[name] = getattr(self.summary if name in _SUMMARY else self, name)
        return {**doc, **self.vineyard}

    @classmethod
    def from_json(cls, doc: dict) -> Record:
        known = {"training", "schema_version", *_FIELDS}
        return cls(**{k: v for k, v in doc.items() if k in known and k not in _SUMMARY},
                   summary=Summary(**{k: doc[k] for k in _SUMMARY}),
                   vineyard={k: v for k, v in doc.items() if k not in known})

    def save(self, path: Path) -> None:
        results.save(path, self.to_json())

    @classmethod
    def load(cls, path: Path) -> Record:
        return cls.from_json(results.load(path))


# The fields of a record between its schema version and the vineyard-aware fields, in order.
_SUMMARY = tuple(f.name for f in fields(Summary))
_FIELDS = ("method", "protocol", "dataset", *_SUMMARY, "points_dropped_nonfinite", "splits",
           "prefixes", "timings", "provenance")


def make_record(inputs: Inputs, evaluation: Evaluation, dropped: int, timings: dict,
                prov: dict, training: dict | None = None) -> Record:
    """The record of a run: its inputs, the evaluation's numbers, and how it was made."""
    vineyard = ({} if evaluation.vineyard is None else
                {**evaluation.vineyard.record_fields(inputs.protocol,
                                                     [s["label"] for s in evaluation.splits]),
                 "loop_closure_curve": evaluation.vineyard.curve})
    return Record(method=inputs.method, protocol=inputs.protocol, dataset=inputs.dataset,
                  summary=evaluation.summary, points_dropped_nonfinite=int(dropped),
                  splits=evaluation.splits,
                  prefixes=evaluation.prefixes, timings=timings, provenance=prov,
                  training=training, vineyard=vineyard)


def same_inputs(record: dict, method: dict, protocol: dict, dataset: dict) -> list[str]:
    """What differs between a record's inputs and a new run's, one phrase each (empty when
    nothing)."""
    diffs = []
    for section, new, keys in (("method", method, ("config_hash", "weights_hash")),
                               ("protocol", protocol, ("hash",)),
                               ("dataset", dataset, ("fingerprint",))):
        for key in keys:
            if record[section].get(key) != new.get(key):
                diffs.append(_difference(record, section, key, new))
    return diffs


def _difference(record: dict, section: str, key: str, new: dict) -> str:
    old = record[section]
    if section == "method" and key == "config_hash":
        before, after = old.get("config") or {}, new.get("config") or {}
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        if "descriptors" in changed or "sha256" in changed:
            return (f"another --descriptors file: the record's is {before.get('descriptors')} "
                    f"(sha256 {str(before.get('sha256'))[:12]}), this run's {after.get('descriptors')} "
                    f"(sha256 {str(after.get('sha256'))[:12]})")
        return "another method config" + (f" ({', '.join(changed)} differ)" if changed else "")
    if section == "dataset":
        return (f"another --data store: the record's is {old.get('store')} (fingerprint "
                f"{old.get('fingerprint')}), this run's {new.get('store')} (fingerprint "
                f"{new.get('fingerprint')})")
    if section == "protocol":
        return f"another protocol definition (hash {old.get('hash')}, this run's {new.get('hash')})"
    return f"other weights (weights_hash {old.get('weights_hash')}, this run's {new.get('weights_hash')})"
