"""The trained-model store: one folder per training, keyed by what decides the trained weights.

The key is (method spec, hash of the method's model config, hash of the training split, training
plan: recipe name, seed and the hash of its settings). The split hash covers each training scan's
content hash and position (vinebench.train.tuples.TrainingSet.hash), so a changed scan, position or
radius makes a new key and a stale model is never reused. Layout, under
`<cache folder>/models` (vinebench.paths.cache_dir()) unless another root is given::

    <method>/<recipe>-seed<seed>-<key digest>/
        checkpoint.pth   the last complete epoch, while training (renamed state.pth at the end)
        state.pth        the last checkpoint of the finished training but its network (model.pth):
                         what a longer training goes on from (the optimiser's state, 2x the weights)
        model.pth        the final network state dict (what `load_weights` reads)
        model.json       the record: key, plan, method config, split, history, sha256 of model.pth

model.pth and model.json are written atomically, model.json last: a folder whose model.json names
the sha256 of its model.pth holds a complete model; anything else is an unfinished training. A
training holds the lock file `<method>/.<folder>.lock` (`training`) from its lookup to its publish,
so two processes sharing a model store never train one model at once: the second waits, then
finds the model complete.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from vinebench.atomic import atomic_write_bytes, atomic_write_text
from vinebench.errors import VinebenchError, file_system_error
from vinebench.hashing import config_hash
from vinebench.locks import exclusive
from vinebench.paths import cache_dir

MODEL_SCHEMA = 1
WEIGHTS_FILE = "model.pth"
RECORD_FILE = "model.json"
CHECKPOINT_FILE = "checkpoint.pth"
STATE_FILE = "state.pth"  # the last checkpoint of a published model: what a longer training continues


class ModelStoreError(VinebenchError):
    """A model folder whose files do not agree."""


class MissingModelError(VinebenchError):
    """A model store given to a run (--models) holds no model trained for the run's cells."""


@dataclass(frozen=True)
class ModelKey:
    method: str
    config_hash: str
    split_hash: str
    recipe: str
    seed: int
    plan_hash: str

    @property
    def digest(self) -> str:
        return config_hash(asdict(self))

    @property
    def folder(self) -> str:
        method = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.method)
        return f"{method}/{self.recipe}-seed{self.seed}-{self.digest}"


@dataclass(frozen=True)
class TrainedModel:
    key: ModelKey
    folder: Path
    weights: Path
    sha256: str
    record: dict
    reused: bool


@dataclass(frozen=True)
class KeptModel:
    """A folder of a model store: `name` is `<method>/<folder>`; `record` is None unless the
    model is complete, and `problem` then says why."""

    name: str
    record: dict | None
    problem: str | None

    @property
    def spec(self) -> str | None:
        return ((self.record or {}).get("key") or {}).get("method")

    def summary(self) -> dict:
        """One row of `vinebench models list`: what the model was trained on and how."""
        r = self.record or {}
        key, plan = r.get("key") or {}, r.get("plan") or {}
        dataset, split = r.get("dataset") or {}, r.get("split") or {}
        made_for = r.get("trained_for") or {}
        return {"method": key.get("method"), "recipe": key.get("recipe"), "seed": key.get("seed"),
                "epochs": (plan.get("settings") or {}).get("epochs"),
                "dataset": dataset.get("name"), "fingerprint": dataset.get("fingerprint"),
                "protocol": made_for.get("protocol"), "cells": made_for.get("cells"),
                "training scans": split.get("scans"), "train_seconds": r.get("train_seconds"),
                "sha256": (r.get("weights") or {}).get("sha256"), "folder": self.name,
                "problem": self.problem}


class ModelStore:
    def __init__(self, root: Path | str | None = None):
        self.root = Path(root) if root is not None else cache_dir() / "models"

    def folder(self, key: ModelKey) -> Path:
        return self.root / key.folder

    def checkpoint(self, key: ModelKey) -> Path:
        return self.folder(key) / CHECKPOINT_FILE

    @contextmanager
    def training(self, key: ModelKey) -> Iterator[None]:
        """Hold the lock of `key`'s model for the block (one trainer of a model at a time)."""
        folder = self.folder(key)
        try:
            folder.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise file_system_error(exc, "write into", folder.parent) from None
        with exclusive(folder.with_name(f".{folder.name}.lock"),
                       f"model {folder}, which another process is training", remove=True):
            yield

    def lookup(self, key: ModelKey) -> TrainedModel | None:
        """The complete model of `key`, or None; a model.pth that does not match its record is an
        error naming the folder."""
        folder = self.folder(key)
        if not (folder / RECORD_FILE).is_file():
            return None
        record, sha = _read_model(folder)
        if record.get("key") != asdict(key):
            raise ModelStoreError(f"model record {folder / RECORD_FILE} names another training: "
                                  f"delete {folder} to train the model again")
        return TrainedModel(key, folder, folder / WEIGHTS_FILE, sha, record, reused=True)

    def kept(self, method: str | None = None) -> list[KeptModel]:
        """Every model folder under the root (of one method spec, when given), in folder order:
        complete ones with their record, the others with what is wrong with them."""
        out = []
        for folder in sorted(self.root.glob("*/*")) if self.root.is_dir() else ():
            if not folder.is_dir() or folder.name.startswith("."):
                continue
            name = folder.relative_to(self.root).as_posix()
            if not (folder / RECORD_FILE).is_file():
                problem = ("an unfinished training (resume it with --resume)"
                           if (folder / CHECKPOINT_FILE).is_file() else f"no {RECORD_FILE}")
                out.append(KeptModel(name, None, problem))
                continue
            try:
                record, _ = _read_model(folder)
            except ModelStoreError as exc:
                out.append(KeptModel(name, None, str(exc)))
                continue
            out.append(KeptModel(name, record, None))
        if method is not None:
            out = [m for m in out if m.record is not None and m.spec == method]
        return out

    def publish(self, key: ModelKey, state_dict: dict[str, Any], record: dict) -> TrainedModel:
        """Write the final weights and their record, and remove the training checkpoint."""
        import torch

        folder = self.folder(key)
        buffer = io.BytesIO()
        torch.save(state_dict, buffer)
        data = buffer.getvalue()
        sha = _sha256(data)
        atomic_write_bytes(folder / WEIGHTS_FILE, data)
        full = {"schema": MODEL_SCHEMA, "key": asdict(key), **record,
                "weights": {"file": WEIGHTS_FILE, "sha256": sha, "bytes": len(data)}}
        atomic_write_text(folder / RECORD_FILE, json.dumps(full, indent=2, allow_nan=False) + "\n")
        self.checkpoint(key).unlink(missing_ok=True)
        return TrainedModel(key, folder, folder / WEIGHTS_FILE, sha, full, reused=False)

    def siblings(self, key: ModelKey) -> list[TrainedModel]:
        """The complete models of the same method, config, training set, recipe and seed as `key`
        under other plans (another number of epochs, say), in folder order."""
        folder = self.folder(key)
        out = []
        for other in sorted(folder.parent.glob(f"{key.recipe}-seed{key.seed}-*")):
            path = other / RECORD_FILE
            if other == folder or not path.is_file():
                continue
            try:
                k = ModelKey(**json.loads(path.read_text())["key"])
            except (OSError, json.JSONDecodeError, KeyError, TypeError):
                continue  # not a model of this store's layout: lookup() would name it when asked
            if (k.method, k.config_hash, k.split_hash) == (key.method, key.config_hash,
                                                           key.split_hash):
                model = self.lookup(k)
                if model is not None:
                    out.append(model)
        return out


def _read_model(folder: Path) -> tuple[dict, str]:
    """The record of the model in `folder` and the sha256 of its model.pth, which must match."""
    record_path, weights = folder / RECORD_FILE, folder / WEIGHTS_FILE
    try:
        record = json.loads(record_path.read_text())
        sha = record["weights"]["sha256"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ModelStoreError(f"model record {record_path} is unreadable ({exc}): delete "
                              f"{folder} to train the model again") from None
    if not weights.is_file() or _sha256(weights.read_bytes()) != sha:
        raise ModelStoreError(f"{weights} is missing or does not match the sha256 in "
                              f"{record_path}: delete {folder} to train the model again")
    return record, sha


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
