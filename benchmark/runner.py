"""One cell of the benchmark: a method on a protocol on a dataset, into one result record."""

from __future__ import annotations

import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Literal

import numpy as np

from vinebench import results
from vinebench.atomic import check_writable
from vinebench.cache import DescriptorCache
from vinebench.checkpoints import check_checkpoint_file
from vinebench.data.clouds import clean_cloud
from vinebench.data.store import DatasetStore
from vinebench.data.verified import check_unchanged
from vinebench.errors import RecordError, VinebenchError
from vinebench.eval.evaluate import Descriptors, Evaluation, Ranker, evaluate, needed_rows
from vinebench.eval.ranking import rank
from vinebench.hashing import code_hash, config_hash
from vinebench.methods.base import (SIMILARITIES, DescriptorsByScan, Learned, Method, MethodEntry,
                                    Reranking, Trainable, device_of)
from vinebench.options import SEED_MAX
from vinebench.paths import portable_name, writable_cache_dir
from vinebench.progress import progress_bar
from vinebench.protocols.base import Protocol
from vinebench.provenance import provenance
from vinebench.registry import method_entry, parse_method_spec, protocol as get_protocol
from vinebench.results import OVERWRITE_MODES
from vinebench.synth.presets import PRESETS, Preset

if TYPE_CHECKING:
    from vinebench.train.cells import SplitModel
    from vinebench.train.recipes import TrainingPlan

Overwrite = Literal["never", "always", "missing"]
EMBED_BATCH = 32


class UntrainableError(VinebenchError):
    """A learned method run without --weights that vinebench cannot train."""


@dataclass(frozen=True)
class RunOptions:
    method: str
    protocol: str
    data: Path | None = None
    out: Path = Path("runs")
    seed: int = 0
    overwrite: Overwrite = "missing"
    quiet: bool = False
    cache: bool = True
    weights: Path | None = None
    device: str | None = None
    preset: Preset = PRESETS["default"]
    verify: bool = True  # check every scan read against its checksum (off only to time the check)
    descriptors: Path | None = None  # `precomputed`: the file holding one descriptor per scan
    similarity: str | None = None    # `precomputed`: how those descriptors are compared
    # Training, for a learned method run without --weights (see vinebench.train):
    recipe: str = "auto"
    epochs: int | None = None
    batch_size: int | None = None
    train_seed: int | None = None    # None: the recipe's seed
    validation: int | None = None    # training scans held out for the training curve
    continued: bool = False          # --epochs continues the recipe's schedule (a budget study)
    models: Path | None = None       # the model store (default: <cache folder>/models)
    train_missing: bool = True       # False (--models DIR): a model must be in `models` already
    say: Callable[[str], None] = print  # where the run says that it trains, and which model it uses


@dataclass(frozen=True)
class RunOutcome:
    path: Path
    record: dict
    reused: bool


def open_data(data: Path | None, dataset: str, preset: Preset = PRESETS["default"],
              verify: bool = True, sensor: str | None = None) -> DatasetStore:
    """The store at `data`, or else the synthetic twin of `dataset` at `preset` (built once into
    the cache folder, with the scans of `sensor` alone when one is named; see vinebench.synth).
    With `sensor` the store is seen as holding that sensor's scans only
    (DatasetStore.for_sensors): what a protocol of one sensor reads, and keys its records by."""
    sensors = None if sensor is None else (sensor,)
    if data is not None:
        store = DatasetStore.open(data, verify=verify)
        return store if sensors is None else store.for_sensors(sensors)
    from vinebench.synth import default_store

    return default_store(dataset, preset, sensors=sensors, verify=verify)


def run(opts: RunOptions) -> RunOutcome:
    """Resolve the names, build the method, open the data, split it, embed the scans, evaluate,
    record, save. Everything that can be checked without the data is checked first."""
    started = time.perf_counter()
    cell = resolve(opts)
    path = results.record_path(opts.out, cell.protocol.dataset, cell.protocol.name,
                               opts.method + record_tag(cell, opts))
    with results.writing(path):
        return _run_cell(cell, path, opts, started)


def _run_cell(cell: Cell, path: Path, opts: RunOptions, started: float) -> RunOutcome:
    """The run of a resolved cell, while this process holds the lock of its record."""
    existing = _existing(path, opts.overwrite)
    method = build(cell, opts)
    plan = training_plan(cell, method, opts)
    store = open_data(opts.data, cell.protocol.dataset, opts.preset, opts.verify,
                      cell.protocol.sensor)
    _check_dataset(cell.protocol, store)
    if existing is not None and opts.overwrite == "never":
        _check_kept(path, existing, record_inputs(cell, method, store), plan)
        return RunOutcome(path, existing, reused=True)
    if existing is not None:
        # The protocol and the data are known before any training: a record of others is refused
        # before a model is trained for it.
        _refuse_other_inputs(path, results.same_inputs(
            existing, existing["method"], {"hash": cell.protocol.hash()}, dataset_doc(store)))
    table = cell.protocol.select(store.table)
    splits = cell.protocol.splits(table)
    t0 = time.perf_counter()
    trained = train_needed(method, plan, store, table, splits, opts, cell.protocol.name)
    train_s = time.perf_counter() - t0
    inputs = record_inputs(cell, method, store, trained)
    if existing is not None:
        _check_reusable(path, existing, inputs)
        return RunOutcome(path, existing, reused=True)
    t0 = time.perf_counter()
    embedded = embed_splits(method, store, table, splits, trained, inputs, opts)
    embed_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    evaluation = evaluate(table, splits, embedded.per_split, ranker(method), method.meta.dim,
                          method.meta.nested_dims, opts.quiet, query_context(store, table),
                          method.meta.similarity)
    timings = {"embed_s": embed_s, "eval_s": time.perf_counter() - t0,
               "total_s": time.perf_counter() - started, **embedded.counts()}
    if trained is not None:
        timings["train_s"] = train_s
    record = make_record(inputs, evaluation, embedded.dropped, timings,
                         provenance(device_of(method), opts.seed), training_doc(trained, splits))
    results.save(path, record)
    return RunOutcome(path, record, reused=False)


@dataclass(frozen=True)
class Cell:
    """What a run's names resolve to."""

    name: str
    variant: str | None
    spec: str
    entry: MethodEntry
    config: dict
    protocol: Protocol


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


@dataclass(frozen=True)
class Embedded:
    per_split: list[Descriptors]  # the descriptors each split is evaluated with
    embedded: int
    dropped: int
    from_cache: int
    from_file: int = 0  # looked up by scan id (DescriptorsByScan), none embedded

    def counts(self) -> dict:
        if self.from_file:
            return {"scans_embedded": 0, "scans_from_cache": 0, "scans_from_file": self.from_file}
        return {"scans_embedded": self.embedded, "scans_from_cache": self.from_cache}


def resolve(opts: RunOptions) -> Cell:
    """The method entry, its full config and the protocol a run names (unknown names refused)."""
    if opts.overwrite not in OVERWRITE_MODES:
        raise VinebenchError(f"--overwrite {opts.overwrite!r}: use one of {', '.join(OVERWRITE_MODES)}")
    for value in (opts.seed, opts.train_seed):
        if value is not None and not 0 <= value <= SEED_MAX:
            raise VinebenchError(f"--seed {value}: give a seed from 0 to {SEED_MAX}")
    name, variant = parse_method_spec(opts.method)
    entry = method_entry(name)
    protocol = get_protocol(opts.protocol)
    config = entry.config_for(variant, **_device_override(entry, opts.device),
                              **_descriptor_override(entry, opts))
    if opts.weights is not None:
        if not entry.meta.learned:
            raise VinebenchError(f"method {name!r} is {entry.meta.kind} and takes no --weights")
        check_checkpoint_file(opts.weights)
    _check_training_options(entry, opts)
    check_models_folder(opts)
    check_writable(opts.out, "--out")
    if opts.cache:
        writable_cache_dir()
    return Cell(name, variant, opts.method, entry, config, protocol)


def record_tag(cell: Cell, opts: RunOptions) -> str:
    """What a record's file name adds to the method spec so that the records of one cell trained
    otherwise sit side by side: `-seed<S>` for a training seed other than the recipe's, and
    `-epochs<N>` for a training continued to N epochs. Empty for the recipe's own training."""
    if not cell.entry.meta.learned or opts.weights is not None:
        return ""
    return tag_of(opts.train_seed, opts.recipe, opts.device,
                  opts.epochs if opts.continued else None)


def tag_of(train_seed: int | None, recipe_name: str, device: str | None,
           continued_epochs: int | None) -> str:
    """The `record_tag` of a learned method's training (recipe 'auto' resolved on `device`)."""
    from vinebench.nn.runtime import resolve_device
    from vinebench.train.recipes import recipe

    tag = ""
    if train_seed is not None and train_seed != recipe(recipe_name, resolve_device(device).type).seed:
        tag += f"-seed{train_seed}"
    if continued_epochs is not None:
        tag += f"-epochs{continued_epochs}"
    return tag


def _check_dataset(protocol: Protocol, store: DatasetStore) -> None:
    if store.dataset != protocol.dataset:
        raise VinebenchError(f"protocol {protocol.name!r} is for dataset {protocol.dataset!r}, but "
                             f"{store.root} holds {store.dataset!r}: pick a {store.dataset} protocol")


def _check_training_options(entry: MethodEntry, opts: RunOptions) -> None:
    given = [flag for flag, value in (("--recipe", None if opts.recipe == "auto" else opts.recipe),
                                      ("--epochs", opts.epochs), ("--batch-size", opts.batch_size),
                                      ("--validation", opts.validation),
                                      ("--models", None if opts.train_missing else opts.models))
             if value is not None]
    if given and not entry.meta.learned:
        raise VinebenchError(f"{given[0]} is for learned methods; method {entry.meta.name!r} is "
                             f"{entry.meta.kind} and trains nothing: leave {given[0]} out")
    if given and opts.weights is not None:
        does = "finds a trained model" if given[0] == "--models" else "trains a model"
        raise VinebenchError(f"{given[0]} {does}, but --weights gives one: leave out "
                             f"{given[0]} or --weights")
    check_training_values(opts.recipe, opts.epochs, opts.batch_size)
    if any(flag != "--models" for flag in given):  # the plan they make, before any data is read
        from vinebench.nn.runtime import resolve_device
        from vinebench.train.cells import plan_for

        plan_for(opts.method, opts.recipe, resolve_device(opts.device).type, opts.epochs,
                 opts.batch_size, opts.train_seed, opts.validation, opts.continued)


def check_training_values(recipe: str = "auto", epochs: int | None = None,
                          batch_size: int | None = None) -> None:
    """A known recipe name and positive counts: what every command that trains checks first."""
    from vinebench.train.recipes import recipe as get_recipe

    get_recipe(recipe)
    for flag, value in (("--epochs", epochs), ("--batch-size", batch_size)):
        if value is not None and value < 1:
            raise VinebenchError(f"{flag} {value}: give a positive number")


def build(cell: Cell, opts: RunOptions) -> Method:
    """The seeded method, with its weights loaded when the run gives them."""
    _seed_everything(opts.seed)
    method = cell.entry.factory(cell.config)
    if isinstance(method, Learned):
        if opts.weights is not None:
            method.load_weights(Path(opts.weights))
        elif not isinstance(method, Trainable) and method.weights_hash is None:
            raise UntrainableError(f"method {cell.name!r} has no trained weights and vinebench cannot "
                                 "train it: pass --weights PATH with a checkpoint of the network")
    return method


def training_plan(cell: Cell, method: Method, opts: RunOptions) -> TrainingPlan | None:
    """The training a learned method without --weights needs (None when it needs none)."""
    if not isinstance(method, Trainable) or opts.weights is not None or method.weights_hash:
        return None
    from vinebench.train.cells import plan_for

    return plan_for(cell.spec, opts.recipe, method.device.type, opts.epochs, opts.batch_size,
                    opts.train_seed, opts.validation, opts.continued)


def train_needed(method: Method, plan: TrainingPlan | None, store: DatasetStore, table, splits,
                 opts: RunOptions, protocol: str | None = None) -> Trained | None:
    """The model of each of the splits' training sets, found in the model store or trained
    (unless opts.train_missing is False: then a missing model is an error)."""
    if plan is None:
        return None
    from vinebench.train.cells import models_for_splits
    from vinebench.train.modelstore import ModelStore

    return Trained(plan, models_for_splits(
        method, store, table, splits, plan, models=ModelStore(opts.models), quiet=opts.quiet,
        say=opts.say, protocol=protocol,
        train_command=None if opts.train_missing else train_command(opts)))


def train_command(opts: RunOptions) -> str:
    """The `vinebench train` that makes the models a run with these options uses."""
    words = ["vinebench", "train", "--method", opts.method, "--protocol", opts.protocol]
    if opts.data is not None:
        words += ["--data", str(opts.data)]
    elif opts.preset.name != PRESETS["default"].name:
        words += ["--preset", opts.preset.name]
    for flag, value in (("--recipe", None if opts.recipe == "auto" else opts.recipe),
                        ("--epochs", opts.epochs), ("--batch-size", opts.batch_size),
                        ("--seed", opts.train_seed), ("--validation", opts.validation),
                        ("--device", opts.device), ("--models", opts.models)):
        if value is not None:
            words += [flag, str(value)]
    if opts.continued:  # a longer budget continues the recipe's model, as `train --resume` does
        words.append("--resume")
    return shlex.join(words)


def check_models_folder(opts: RunOptions) -> None:
    """--models DIR without training: DIR must hold a complete model of the method, checked
    before any data is opened (a twin can take minutes to build)."""
    if opts.train_missing or opts.models is None:
        return
    from vinebench.train.modelstore import MissingModelError, ModelStore

    folder = Path(opts.models)
    if not folder.is_dir():
        raise MissingModelError(f"--models {folder}: no such folder; train a model into it "
                                f"with `{train_command(opts)}`")
    if not ModelStore(folder).kept(opts.method):
        raise MissingModelError(f"--models {folder} holds no complete {opts.method} model; train "
                                f"one with `{train_command(opts)}`")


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


def record_inputs(cell: Cell, method: Method, store: DatasetStore,
                  trained: Trained | None = None) -> Inputs:
    weights_hash = (trained.weights_hash if trained is not None else
                    (method.weights_hash if isinstance(method, Learned) else None) or "none")
    meta = cell.entry.meta
    return Inputs(
        method={"name": cell.name, "variant": cell.variant, "spec": cell.spec, "family": meta.family,
                "kind": meta.kind, "dim": int(method.meta.dim), "similarity": method.meta.similarity,
                "params": meta.params, "config": cell.config, "config_hash": config_hash(cell.config),
                "weights_hash": weights_hash,
                **({"descriptors": method.source} if isinstance(method, DescriptorsByScan) else {})},
        protocol={"name": cell.protocol.name, "kind": cell.protocol.kind,
                  "hash": cell.protocol.hash(), "config": cell.protocol.config()},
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


def _check_reusable(path: Path, existing: dict, inputs: Inputs) -> None:
    _refuse_other_inputs(path, results.same_inputs(existing, inputs.method, inputs.protocol,
                                                   inputs.dataset))


def _refuse_other_inputs(path: Path, diffs: list[str]) -> None:
    if diffs:
        raise RecordError(f"record {path} was made from other inputs ({'; '.join(diffs)}): "
                          "rerun with --overwrite always to replace it, or pick another --out")


def _check_kept(path: Path, existing: dict, inputs: Inputs, plan: TrainingPlan | None) -> None:
    """Refuse to serve the record that --overwrite never keeps as this run's when it was made
    from other inputs. A model still to be trained is compared by its training plan, since its
    weights are not known before it is trained."""
    method = inputs.method
    if plan is not None:
        method = {**method, "weights_hash": existing["method"].get("weights_hash")}
    diffs = results.same_inputs(existing, method, inputs.protocol, inputs.dataset)
    if plan is not None and (existing.get("training") or {}).get("plan_hash") != plan.hash():
        diffs.append("the training plan differs")
    if diffs:
        raise RecordError(f"record {path} was made from other inputs than this run's "
                          f"({'; '.join(diffs)}); --overwrite never keeps it as it is, so this run "
                          "has no numbers: rerun with --overwrite always to replace it, or pick "
                          "another --out")


def embed_splits(method: Method, store: DatasetStore, table, splits, trained: Trained | None,
                 inputs: Inputs, opts: RunOptions) -> Embedded:
    """Descriptors of the table rows each split's pairs use, through the descriptor cache unless
    the run turns it off: with the method as it is, or with each split's trained model loaded in
    turn; a method holding its descriptors by scan id gives them itself."""
    if isinstance(method, DescriptorsByScan):
        rows = needed_rows(splits)
        vectors = method.descriptors_of(table["scan_id"].to_numpy()[rows].tolist())
        return Embedded([Descriptors(rows, vectors)] * len(splits), 0, 0, 0, from_file=len(rows))
    groups = ([(tuple(range(len(splits))), None)] if trained is None else
              [(m.splits, m.model.weights) for m in trained.models])
    per_split: list[Descriptors | None] = [None] * len(splits)
    embedded = dropped = from_cache = 0
    if opts.cache and store.verify:  # cached descriptors skip the checksums of reading a scan
        check_unchanged(store)
    cache = DescriptorCache() if opts.cache else None
    try:
        for members, weights in groups:
            if weights is not None:
                method.load_weights(weights)
            rows = needed_rows([splits[i] for i in members])
            vectors, d, c = embed_rows(method, store, table, rows, cache, opts.quiet,
                                       inputs.cache_key(getattr(method, "weights_hash", None)))
            for i in members:
                per_split[i] = Descriptors(rows, vectors)
            embedded, dropped, from_cache = embedded + len(rows) - c, dropped + d, from_cache + c
    finally:
        if cache is not None:
            cache.close()
    return Embedded(per_split, embedded, dropped, from_cache)


def ranker(method: Method) -> Ranker:
    if isinstance(method, Reranking):
        return method.rank
    return lambda database, queries, k: rank(database, queries, method.meta.similarity, k)


def query_context(store: DatasetStore, table):
    """What the vineyard-aware scores read of the protocol's scans: positions, the trajectory's
    row labels (vinebench.data.rows), campaigns and months."""
    from vinebench.data.rows import store_labels
    from vinebench.eval.outcomes import QueryContext

    labels = store_labels(store).for_table(table)
    return QueryContext(table[["easting", "northing"]].to_numpy(np.float64), labels,
                        table["campaign"].astype(str).to_numpy(), table["month"].to_numpy(np.int64))


def make_record(inputs: Inputs, evaluation: Evaluation, dropped: int, timings: dict,
                prov: dict, training: dict | None = None) -> dict:
    full = evaluation.summary
    vineyard = ({} if evaluation.vineyard is None else
                {**evaluation.vineyard.record_fields(inputs.protocol,
                                                     [s["label"] for s in evaluation.splits]),
                 "loop_closure_curve": evaluation.vineyard.curve})
    return {**({"training": training} if training is not None else {}),
        "schema_version": results.SCHEMA_VERSION,
        "method": inputs.method,
        "protocol": inputs.protocol,
        "dataset": inputs.dataset,
        "recall_at": full.recall_at,
        "recall_at_1pct": full.recall_at_1pct,
        "mrr": full.mrr,
        "queries_evaluated": full.queries_evaluated,
        "queries_skipped": full.queries_skipped,
        "pairs": full.pairs,
        "pairs_without_matches": full.pairs_without_matches,
        "points_dropped_nonfinite": int(dropped),
        "splits": evaluation.splits,
        "prefixes": evaluation.prefixes,
        "timings": timings,
        "provenance": prov,
        **vineyard,
    }


def embed_rows(method, store: DatasetStore, table, rows: np.ndarray, cache: DescriptorCache | None,
               quiet: bool, key: tuple[str, str, str, str]) -> tuple[np.ndarray, int, int]:
    """Descriptors of table rows `rows`, from the cache where possible: (descriptors, dropped, cached)."""
    dim = int(method.meta.dim)
    out = np.empty((len(rows), dim), dtype=np.float32)
    shas = table["sha"].to_numpy()[rows]
    ids = table["scan_id"].to_numpy()[rows]
    store_row = store_rows(store, ids)
    cached = cache.get(key, list(dict.fromkeys(shas)), dim) if cache is not None else {}
    dropped = 0
    todo = []
    for i, sha in enumerate(shas):
        if sha in cached:
            out[i], d = cached[sha]
            dropped += d
        else:
            todo.append(i)
    with progress_bar(len(rows), f"embedding ({method.meta.name})", quiet) as advance:
        advance(len(rows) - len(todo))
        for start in range(0, len(todo), EMBED_BATCH):
            batch = todo[start:start + EMBED_BATCH]
            clouds, counts = [], []
            for i in batch:
                cloud, d = clean_cloud(store.cloud(store_row[i]), f"scan {ids[i]} of {store.root}")
                clouds.append(cloud)
                counts.append(d)
            desc = np.asarray(method.embed(clouds), dtype=np.float32)
            if desc.shape != (len(batch), dim):
                raise VinebenchError(f"method {method.meta.name!r} returned descriptors of shape "
                                     f"{desc.shape} for {len(batch)} clouds; expected {(len(batch), dim)}")
            if not np.isfinite(desc).all():
                raise VinebenchError(f"method {method.meta.name!r} returned NaN or infinite descriptors")
            out[batch] = desc
            dropped += sum(counts)
            if cache is not None:
                cache.put(key, [(shas[i], desc[j], counts[j]) for j, i in enumerate(batch)])
            advance(len(batch))
    return out, dropped, len(rows) - len(todo)


def store_rows(store: DatasetStore, scan_ids: np.ndarray) -> np.ndarray:
    """Rows of the store's table holding the given scan ids."""
    where = {sid: i for i, sid in enumerate(store.table["scan_id"])}
    return np.array([where[sid] for sid in scan_ids], dtype=np.int64)


def _existing(path: Path, overwrite: str) -> dict | None:
    if overwrite == "always" or not path.exists():
        return None
    if overwrite == "never":
        try:
            return results.load(path)
        except RecordError:
            raise RecordError(f"record {path} exists but is unreadable, and --overwrite never keeps "
                              "it: delete it or rerun with --overwrite always") from None
    return results.load(path)


def _device_override(entry, device: str | None) -> dict:
    if device is None:
        return {}
    if device not in ("auto", "cpu", "cuda"):
        raise VinebenchError(f"--device {device!r}: use auto, cpu or cuda")
    if "device" in entry.defaults:
        return {"device": device}
    if device == "cuda":
        raise VinebenchError(f"method {entry.meta.name!r} runs on the CPU only; leave out --device cuda")
    return {}


def _descriptor_override(entry: MethodEntry, opts: RunOptions) -> dict:
    """--descriptors FILE and --similarity: given exactly when the method reads its descriptors
    from a file (`precomputed`), whose SHA-256 then keys the config."""
    from vinebench.interop.descriptors import file_sha256

    name = entry.meta.name
    given = [flag for flag, value in (("--descriptors", opts.descriptors),
                                      ("--similarity", opts.similarity)) if value is not None]
    if "descriptors" not in entry.defaults:
        if given:
            raise VinebenchError(f"{given[0]} is for --method precomputed; method {name!r} computes "
                                 f"its own descriptors: leave {given[0]} out")
        return {}
    if opts.descriptors is None:
        raise VinebenchError(f"method {name!r} needs --descriptors FILE: one descriptor per scan in "
                             "a .npy, .npz or .h5 file (docs/interop.md, 'Descriptors computed "
                             "elsewhere')")
    if opts.similarity not in SIMILARITIES:
        given_as = "" if opts.similarity is None else f", not {opts.similarity!r}"
        raise VinebenchError(f"method {name!r} needs --similarity {' or '.join(SIMILARITIES)}"
                             f"{given_as}: how its descriptors are compared")
    path = Path(opts.descriptors).absolute()
    return {"descriptors": str(path), "similarity": opts.similarity, "sha256": file_sha256(path)}


def _seed_everything(seed: int) -> None:
    np.random.seed(seed % (2**32))
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)
