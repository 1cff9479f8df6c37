"""Result records: one JSON file per (method + variant, protocol, dataset), validated on load.

A record is written only when its run is complete, through a temporary file and a rename, so a
reader never sees half of one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vinebench.atomic import TMP_MARK, atomic_write_text
from vinebench.errors import RecordError

SCHEMA_VERSION = 1
N_RECALL = 25
# What `--overwrite` does with an existing record: keep it, recompute it, or reuse it when its
# inputs are the same.
OVERWRITE_MODES = ("never", "always", "missing")

_REQUIRED: dict[str, type | tuple[type, ...]] = {
    "schema_version": int,
    "method": dict,
    "protocol": dict,
    "dataset": dict,
    "recall_at": (list, type(None)),
    "recall_at_1pct": (float, int, type(None)),
    "mrr": (float, int, type(None)),
    "queries_evaluated": int,
    "queries_skipped": int,
    "splits": list,
    "prefixes": dict,
    "timings": dict,
    "provenance": dict,
}
_NESTED = {
    "method": ("name", "spec", "config", "config_hash", "weights_hash", "similarity", "dim"),
    "protocol": ("name", "hash"),
    "dataset": ("name", "fingerprint", "synthetic"),
}


def record_path(out: Path, dataset: str, protocol: str, method_spec: str) -> Path:
    return Path(out) / dataset / protocol / f"{method_spec}.json"


def _check_recall(where: str, value: Any) -> None:
    if value is None:
        return
    if (not isinstance(value, list) or len(value) != N_RECALL
            or not all(isinstance(v, (int, float)) and 0 <= v <= 100 for v in value)):
        raise RecordError(f"{where}: recall_at must be a list of {N_RECALL} percentages")
    if any(b < a - 1e-9 for a, b in zip(value, value[1:])):
        raise RecordError(f"{where}: recall_at must not decrease with N")


def validate(record: Any, where: str) -> dict:
    """The record if it is well-formed; otherwise a RecordError naming `where` and the problem."""
    if not isinstance(record, dict):
        raise RecordError(f"{where}: a record must be a JSON object")
    if record.get("schema_version") != SCHEMA_VERSION:
        raise RecordError(f"{where}: schema_version {record.get('schema_version')!r}, expected "
                          f"{SCHEMA_VERSION}: rerun it with --overwrite always")
    for key, kind in _REQUIRED.items():
        if key not in record:
            raise RecordError(f"{where}: field {key!r} is missing")
        if not isinstance(record[key], kind) or isinstance(record[key], bool) and kind is int:
            raise RecordError(f"{where}: field {key!r} has type {type(record[key]).__name__}")
    for key, subkeys in _NESTED.items():
        for sub in subkeys:
            if sub not in record[key]:
                raise RecordError(f"{where}: field {key}.{sub} is missing")
    _check_recall(where, record["recall_at"])
    r1 = record["recall_at_1pct"]
    if r1 is not None and not (0 <= r1 <= 100 and math.isfinite(r1)):
        raise RecordError(f"{where}: recall_at_1pct {r1!r} is not a percentage")
    for split in record["splits"]:
        for pair in split.get("pairs", []):
            _check_recall(f"{where} (pair {pair.get('label')!r})", pair.get("recall_at"))
    return record


def load(path: Path | str) -> dict:
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except OSError as exc:
        raise RecordError(f"record {path} cannot be read: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RecordError(f"record {path} is not valid JSON ({exc}): delete it or rerun with "
                          "--overwrite always") from None
    return validate(record, f"record {path}")


def save(path: Path, record: dict) -> None:
    validate(record, f"record for {path}")
    atomic_write_text(path, json.dumps(record, indent=1, allow_nan=False) + "\n")


def iter_records(root: Path | str) -> Iterator[tuple[Path, dict]]:
    """Every record under `root`, validated, in path order (temporary files skipped)."""
    for path in sorted(Path(root).rglob("*.json")):
        if TMP_MARK not in path.name:
            yield path, load(path)


def same_inputs(record: dict, method: dict, protocol: dict, dataset: dict) -> list[str]:
    """What differs between a record's inputs and a new run's (empty when nothing)."""
    diffs = []
    for section, new, keys in (("method", method, ("config_hash", "weights_hash")),
                               ("protocol", protocol, ("hash",)),
                               ("dataset", dataset, ("fingerprint",))):
        for key in keys:
            if record[section].get(key) != new.get(key):
                diffs.append(f"{section}.{key}")
    return diffs
