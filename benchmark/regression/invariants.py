"""What every result record must satisfy, checked on a whole results folder.

- Recall@1 <= Recall@5 <= ... <= Recall@25, overall and in every split and pair;
- Recall@1 <= Recall@1% wherever the 1% cut (vinebench.eval.metrics.one_percent) is at least 1,
  which it always is: per pair, and in the record's and splits' means over the same pairs;
- counts that add up: each pair's ranks are its evaluated queries, each split's evaluated and
  skipped queries are its pairs' sums, the record's are its splits' sums;
- a schema version this vinebench reads;
- complete provenance: every field `vinebench.provenance.provenance` writes, none empty;
- a protocol hash equal to today's catalogue's: a record of a changed protocol is stale, and is
  named with the command that refreshes it.

A file that is not a record at all (a `vinebench bench` output such as results/bench/latency.json)
is left alone; one that fails to load is a problem.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from vinebench import results
from vinebench.errors import RecordError, UnknownNameError
from vinebench.paths import folder_of

PROVENANCE_FIELDS = ("vinebench", "git", "python", "numpy", "torch", "platform", "device", "seed",
                     "date")
EPS = 1e-9
# The fixes of vinebench.results' messages that name a rerun of the record.
_RUN_FIX = re.compile(r"(delete it or |put it back beside the record or )?rerun (it |the record )?"
                      r"with --overwrite always")


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def check_folder(root: Path, refresh: dict[Path, str] | None = None) -> list[Problem]:
    """Every problem of every record under `root`. `refresh` maps a folder to the command that
    remakes its records (the regression baselines: `vinebench check --update`)."""
    problems: list[Problem] = []

    def unreadable(path: Path, exc: RecordError) -> None:
        if not _is_benchmark_output(path):
            message = str(exc).replace(f"record {path}: ", "")
            command = _refresh(path, refresh)
            if command is not None:  # a baseline is remade by its command, not by a run
                message = _RUN_FIX.sub(f"remake it with `{command}`", message)
            problems.append(Problem(path, message))

    for path, record in results.iter_records(root, on_error=unreadable):
        problems += [Problem(path, m) for m in record_problems(record, path, _refresh(path, refresh))]
    return problems


def record_problems(record: dict, path: Path, refresh: str | None = None) -> list[str]:
    """What is wrong with one loaded record (empty when nothing)."""
    out = _recall_problems("", record)
    for split in record["splits"]:
        out += _recall_problems(f"split {split.get('label')!r}: ", split)
        for pair in split.get("pairs", []):
            out += _recall_problems(f"pair {pair.get('label')!r}: ", pair)
            out += _pair_count_problems(pair)
    out += _count_problems(record)
    if record["schema_version"] not in results.READABLE_SCHEMAS:
        out.append(f"schema_version {record['schema_version']} cannot be read")
    prov = record.get("provenance") or {}
    missing = [k for k in PROVENANCE_FIELDS if prov.get(k) in (None, "", {})]
    if isinstance(prov.get("git"), dict) and prov["git"].get("commit") in (None, ""):
        missing.append("git.commit")
    if missing:
        out.append(f"provenance lacks {', '.join(missing)}: rerun it from a vinebench checkout")
    stale = stale_protocol(record)
    if stale:
        out.append(f"{stale}: refresh it with `{refresh or refresh_command(record, path)}`")
    return out


def stale_protocol(record: dict) -> str | None:
    """Why the record's protocol is not today's (None when it is)."""
    from vinebench.registry import protocol

    name = record["protocol"]["name"]
    try:
        today = protocol(name).hash()
    except UnknownNameError:
        return f"stale: protocol {name!r} is no longer in the catalogue"
    if record["protocol"]["hash"] != today:
        return (f"stale: protocol {name} changed since the record was made (hash "
                f"{record['protocol']['hash']}, today {today})")
    return None


def refresh_command(record: dict, path: Path) -> str:
    """The `vinebench run` that remakes the record in place."""
    method, dataset = record["method"], record["dataset"]
    out = path.parent.parent.parent
    source = dataset.get("source") or {}
    if dataset.get("synthetic") and source.get("preset"):
        data = f"--preset {source['preset']}"
        if source.get("seed"):
            data += f" (twin seed {source['seed']})"
    else:
        data = f"--data {folder_of(dataset.get('store')) or 'STORE'}"
    training = record.get("training") or {}
    recipe = f" --recipe {training['recipe']}" if training.get("recipe") else ""
    return (f"vinebench run --method {method['spec']} --protocol {record['protocol']['name']} "
            f"{data}{recipe} --out {out} --overwrite always")


def _refresh(path: Path, refresh: dict[Path, str] | None) -> str | None:
    for folder, command in (refresh or {}).items():
        if Path(folder) in path.parents:
            return command
    return None


def _recall_problems(where: str, m: dict) -> list[str]:
    out = []
    r = m.get("recall_at")
    if r is not None and any(b < a - EPS for a, b in zip(r, r[1:])):
        out.append(f"{where}Recall@N decreases with N")
    r1pct = m.get("recall_at_1pct")
    if r is not None and r1pct is not None and r[0] > r1pct + EPS:
        out.append(f"{where}Recall@1 {r[0]:.4f} is above Recall@1% {r1pct:.4f}")
    return out


def _pair_count_problems(pair: dict) -> list[str]:
    label = pair.get("label")
    out = []
    if len(pair.get("first_hit", [])) != pair.get("queries_evaluated"):
        out.append(f"pair {label!r}: {len(pair.get('first_hit', []))} ranks for "
                   f"{pair.get('queries_evaluated')} evaluated queries")
    return out


def _count_problems(record: dict) -> list[str]:
    out = []
    for key in ("queries_evaluated", "queries_skipped"):
        split_sum = sum(s.get(key, 0) for s in record["splits"])
        if split_sum != record[key]:
            out.append(f"{key} {record[key]} is not its splits' sum {split_sum}")
        for split in record["splits"]:
            pairs = split.get("pairs")
            if pairs is not None and sum(p.get(key, 0) for p in pairs) != split.get(key):
                out.append(f"split {split.get('label')!r}: {key} {split.get(key)} is not its "
                           f"pairs' sum {sum(p.get(key, 0) for p in pairs)}")
    if "pairs" in record:
        n_pairs = sum(len(s.get("pairs", [])) for s in record["splits"])
        if n_pairs != record["pairs"]:
            out.append(f"pairs {record['pairs']} is not the {n_pairs} pairs of its splits")
    return out


def _is_benchmark_output(path: Path) -> bool:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and "schema_version" not in doc and isinstance(doc.get("benchmark"), str)
