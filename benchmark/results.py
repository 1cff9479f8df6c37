"""Result records: one JSON file per (method + variant, protocol, dataset), validated on load.

A record is written only when its run is complete, through a temporary file and a rename, so a
reader never sees half of one; its writer holds the record's lock (vinebench.record_lock), so two
processes sharing a results folder never write one record at once.

Schema 2 keeps the per-pair and per-query detail in a compressed sidecar beside the JSON,
`<method>.detail-<sha>.json.gz`: for every pair of every split its label, database size, skipped
queries and the first-hit rank of each evaluated query (`first_hit`, and `prefix_first_hit` for
each Matryoshka size but the full one, whose ranks are `first_hit`). The JSON names the sidecar
and its SHA-256 under `detail`; the sidecar is written first under its content-named path, then
the JSON, whose rename commits both. `load` reads both and returns the whole record, every pair's
metrics derived from its ranks, exactly as the run made it. Schema 1 records (every pair's
metrics inline, no ranks) are still read.

Schema 3 adds each query's top-1 class, whether it has a true match and its row-aware rank, and
the loop-closure curve, to the sidecar. Schema 4 moves each query's top-1 index and distance out
of it into a binary file of their own (vinebench.top1_file), named under `detail.top1`: only a
copy of the record that lacks that file (such as one kept in git) loads without them.
"""

from __future__ import annotations

import gzip
import json
import math
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from vinebench import record_files, top1_file
from vinebench.atomic import TMP_MARK, atomic_write_text
from vinebench.errors import RecordError

SCHEMA_VERSION = 4
READABLE_SCHEMAS = (1, 2, 3, 4)
DETAIL_MARK = ".detail-"
DETAIL_SUFFIX = ".json.gz"
SIDECAR = record_files.Kind(DETAIL_MARK, DETAIL_SUFFIX, "detail", "sidecar", "detail",
                            "rerun the record with --overwrite always")
TOP1 = record_files.Kind(top1_file.MARK, top1_file.SUFFIX, "detail.top1", "top-1 file", "top-1",
                         "delete it (the record loads without it) or rerun with --overwrite always")
# What the sidecar keeps of each pair; the pair's metrics are derived from these.
_DETAIL_KEYS = ("label", "n_database", "queries_skipped", "first_hit")
# ... and, from schema 3, each query's top-1 outcome and the record's loop-closure curve
# (CURVE_KEY) when the run scored them; schema 3 kept the top-1 index and distance here too
# (vinebench.top1_file.KEYS), schema 4 in a file of their own.
_TOP1_KEYS = ("top1_class", "positive", "row_first_hit")
CURVE_KEY = "loop_closure_curve"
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
    _check_schema(record, where)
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
        if not isinstance(split, dict) or not isinstance(split.get("pairs", []), list):
            raise RecordError(f"{where}: every split must be an object with a list of pairs")
        for pair in split.get("pairs", []):
            _check_recall(f"{where} (pair {pair.get('label')!r})", pair.get("recall_at"))
            if record["schema_version"] >= 2:
                hits = pair.get("first_hit")
                ranks = [hits, *(pair.get("prefix_first_hit") or {}).values()]
                if not all(isinstance(r, list) and len(r) == pair.get("queries_evaluated")
                           for r in ranks):
                    raise RecordError(f"{where} (pair {pair.get('label')!r}): first_hit and "
                                      "prefix_first_hit must hold one rank per evaluated query")
    return record


def _check_schema(record: Any, where: str) -> None:
    if not isinstance(record, dict):
        raise RecordError(f"{where}: a record must be a JSON object")
    if "schema_version" not in record:
        raise RecordError(f"{where}: not a result record (it has no schema_version): move it out "
                          "of the results folder")
    version = record.get("schema_version")
    if version not in READABLE_SCHEMAS:
        fix = ("upgrade vinebench to read it" if isinstance(version, int) and version > SCHEMA_VERSION
               else "rerun it with --overwrite always")
        raise RecordError(f"{where}: schema_version {version!r}, this vinebench reads "
                          f"{', '.join(map(str, READABLE_SCHEMAS))}: {fix}")


def load(path: Path | str) -> dict:
    """The record at `path`, with its sidecar's detail (schema 2), validated."""
    return _load(Path(path), retry=True)


def _load(path: Path, retry: bool) -> dict:
    where = f"record {path}"
    record = _read_json(path)
    _check_schema(record, where)
    if record["schema_version"] >= 2:
        detail = record.get("detail")
        try:
            record = _with_detail(record, path)
        except FileNotFoundError:
            # A writer may have replaced the record (and removed this sidecar) since it was read.
            again = _read_json(path) if retry else None
            if not isinstance(again, dict) or again.get("detail") == detail:
                raise RecordError(f"{where}: its detail file {_detail_path(path, detail)} is missing: "
                                  "put it back beside the record or rerun with --overwrite always") from None
            return _load(path, retry=False)
    return check_numbers(validate(record, where), path)


def check_numbers(record: dict, path: Path) -> dict:
    """The record if its summary numbers are those its per-query ranks give
    (vinebench.record_numbers); otherwise a RecordError naming the file and the fix."""
    from vinebench.record_numbers import mismatches

    wrong = mismatches(record)
    if wrong:
        more = f" (and {len(wrong) - 1} more)" if len(wrong) > 1 else ""
        raise RecordError(f"record {path}: its numbers disagree with its per-query detail "
                          f"({wrong[0]}{more}): the record was edited or damaged; rerun it with "
                          "--overwrite always")
    return record


def save(path: Path, record: dict) -> None:
    """Write the record's sidecar, then its JSON (the commit), then remove sidecars it replaced."""
    path = Path(path)
    validate(record, f"record for {path}")
    if record["schema_version"] != SCHEMA_VERSION:
        raise RecordError(f"record for {path}: only schema_version {SCHEMA_VERSION} is written")
    from vinebench.record_lock import writing

    with writing(path):
        _save(path, record)


def _save(path: Path, record: dict) -> None:
    pairs = [pair for split in record["splits"] for pair in split["pairs"]]
    try:
        retrievals = top1_file.encode(pairs)
    except ValueError as exc:
        raise RecordError(f"record for {path}: {exc}") from None
    written: list[Path] = []
    try:
        detail = record_files.write(path, SIDECAR, _detail_bytes(record), written)
        if retrievals is not None:
            detail["top1"] = record_files.write(path, TOP1, retrievals, written)
        doc = {**{k: v for k, v in record.items() if k != CURVE_KEY},
               "splits": [{k: v for k, v in split.items() if k != "pairs"}
                          for split in record["splits"]],
               "detail": detail}
        atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    except BaseException:
        for made in written:
            made.unlink(missing_ok=True)
        raise
    kept = {path.with_name(info["file"]) for info in (detail, detail.get("top1")) if info}
    for old in companion_files(path):
        if old not in kept:
            old.unlink(missing_ok=True)


def detail_files(path: Path) -> list[Path]:
    """The sidecar files beside record `path` (normally one)."""
    return record_files.beside(Path(path), SIDECAR)


def companion_files(path: Path) -> list[Path]:
    """Every file that belongs to record `path`: its sidecars and its top-1 files."""
    path = Path(path)
    return detail_files(path) + record_files.beside(path, TOP1)


def iter_records(root: Path | str, on_error: Callable[[Path, RecordError], None] | None = None
                 ) -> Iterator[tuple[Path, dict]]:
    """Every record under `root`, with its detail, validated, in path order (temporary files and
    sidecars skipped). A file that is not a valid record raises, or with `on_error` is passed to
    it and skipped."""
    for path in sorted(Path(root).rglob("*.json")):
        if TMP_MARK in path.name:
            continue
        try:
            record = load(path)
        except RecordError as exc:
            if on_error is None:
                raise
            on_error(path, exc)
            continue
        yield path, record


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise RecordError(f"record {path} cannot be read: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RecordError(f"record {path} is not valid JSON ({exc}): delete it or rerun with "
                          "--overwrite always") from None


def _detail_path(path: Path, detail: Any) -> Path:
    return record_files.named(path, detail, SIDECAR)


def _detail_bytes(record: dict) -> bytes:
    full = str(record["method"]["dim"])  # the full size's ranks are first_hit: kept once
    splits = []
    for split in record["splits"]:
        pairs = []
        for pair in split["pairs"]:
            kept = {key: pair[key] for key in _DETAIL_KEYS}
            kept.update({key: pair[key] for key in _TOP1_KEYS if key in pair})
            if "prefix_first_hit" in pair:
                kept["prefix_first_hit"] = {d: r for d, r in pair["prefix_first_hit"].items()
                                            if not (d == full and r == pair["first_hit"])}
            pairs.append(kept)
        splits.append({"label": split["label"], "pairs": pairs})
    doc = {"schema_version": SCHEMA_VERSION, "splits": splits}
    if CURVE_KEY in record:
        doc[CURVE_KEY] = record[CURVE_KEY]
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    return gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0)


def _with_detail(record: dict, path: Path) -> dict:
    """The record with each split's pairs rebuilt from the sidecar; RecordError when damaged,
    FileNotFoundError when it is not there."""
    from vinebench.eval.metrics import MISS, from_first_hit

    info = record.get("detail")
    sidecar = _detail_path(path, info)
    full = str(record.get("method", {}).get("dim"))
    data = record_files.read(sidecar, info, SIDECAR, path)

    def damaged(why: str) -> RecordError:
        return record_files.damaged(SIDECAR, sidecar, path, why)

    try:
        detail = json.loads(gzip.decompress(data))
    except (OSError, EOFError, zlib.error, ValueError) as exc:
        raise damaged(str(exc)) from None
    splits = record.get("splits")
    if (not isinstance(detail, dict) or not isinstance(splits, list)
            or [s.get("label") for s in detail.get("splits", [])] != [
                s.get("label") if isinstance(s, dict) else None for s in splits]):
        raise damaged("its splits are not the record's")
    rebuilt = []
    for split, kept in zip(splits, detail["splits"]):
        try:
            pairs = []
            for p in kept["pairs"]:
                if not all(isinstance(r, int) and r >= MISS for r in p["first_hit"]):
                    raise ValueError("first_hit must hold ranks >= -1")
                pair = from_first_hit(p["label"], p["first_hit"], p["n_database"],
                                      p["queries_skipped"]).to_dict()
                if "prefix_first_hit" in p:
                    ranks = dict(p["prefix_first_hit"])
                    if full in record.get("prefixes", {}) and full not in ranks:
                        ranks[full] = pair["first_hit"]
                    pair["prefix_first_hit"] = {d: ranks[d] for d in sorted(ranks, key=int)}
                pair.update(_top1_detail(p))
                pairs.append(pair)
        except (KeyError, TypeError, ValueError) as exc:
            raise damaged(f"a pair of split {split.get('label')!r} is malformed: {exc}") from None
        if sum(p["queries_evaluated"] for p in pairs) != split.get("queries_evaluated"):
            raise damaged(f"split {split.get('label')!r} counts other queries than the record")
        rebuilt.append({**split, "pairs": pairs})
    _with_retrievals([pair for split in rebuilt for pair in split["pairs"]], path, info.get("top1"))
    curve = {CURVE_KEY: detail[CURVE_KEY]} if isinstance(detail.get(CURVE_KEY), dict) else {}
    return {k: v for k, v in record.items() if k != "detail"} | {"splits": rebuilt} | curve


def _with_retrievals(pairs: list[dict], path: Path, info: Any) -> None:
    """Add each query's top-1 index and distance from the record's top-1 file (`info`: its
    `detail.top1`) to `pairs`; a copy of the record without that file loads without them."""
    if info is None:
        return
    target = record_files.named(path, info, TOP1)
    try:
        data = record_files.read(target, info, TOP1, path)
    except FileNotFoundError:
        return
    try:
        if not all("top1_class" in pair for pair in pairs):
            raise ValueError("the record's sidecar has no top-1 outcomes to go with it")
        found = top1_file.decode(data, [len(pair["top1_class"]) for pair in pairs])
    except ValueError as exc:
        raise record_files.damaged(TOP1, target, path, str(exc)) from None
    for pair, extra in zip(pairs, found):
        pair.update(extra)


def _top1_detail(kept: dict) -> dict:
    """A sidecar pair's top-1 detail (schema 3 and 4), checked: one entry per query, or none."""
    inline = top1_file.KEYS if any(k in kept for k in top1_file.KEYS) else ()  # as in schema 3
    keys = (*inline, *_TOP1_KEYS)
    missing = [k for k in keys if k not in kept]
    if len(missing) == len(keys):
        return {}
    if missing:
        raise ValueError(f"top-1 detail without {', '.join(sorted(missing))}")
    n = len(kept["first_hit"]) + kept["queries_skipped"]
    if any(len(kept[k]) != n for k in keys if k != "row_first_hit") or len(
            kept["row_first_hit"]) != len(kept["first_hit"]):
        raise ValueError("top-1 detail does not hold one entry per query")
    return {k: kept[k] for k in keys}
