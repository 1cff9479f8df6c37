"""What tests/test_identity.py compares: the records and report that a fixed set of commands makes
on the tiny twin, reduced to per-part digests of everything but the timings, the date and the
code revision, and the twin's build times (the only fields that change from one run of the same
code to the next)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
from pathlib import Path

PROTOCOL = ["--protocol", "tempo_livox_zones", "--preset", "tiny"]
# The handcrafted methods, and a learned one trained with the smoke recipe first.
COMMANDS = [
    ["run", "--method", "random"],
    ["run", "--method", "scan_context"],
    ["train", "--method", "minkunext_vine", "--recipe", "smoke"],
    ["run", "--method", "minkunext_vine", "--recipe", "smoke"],
]
_CHANGING = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ|\b[0-9a-f]{40}\b")


def make(python: str, cache: Path, work: Path) -> Path:
    """Run COMMANDS and the report with the `vinebench` of `python`; the folder they wrote."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["VINEBENCH_CACHE"] = str(cache)
    for command in COMMANDS:
        models = ["--models", str(work / "models")] if "--recipe" in command else []
        out = ["--out", str(work / "results")] if command[0] == "run" else []
        subprocess.run([python, "-m", "vinebench", *command, *PROTOCOL, *models, *out, "--quiet"],
                       env=env, check=True, capture_output=True)
    subprocess.run([python, "-m", "vinebench", "report", "--results", str(work / "results"),
                    "--out", str(work / "report"), "--format", "md,csv"], env=env, check=True,
                   capture_output=True, cwd=work)
    return work


def _digest(value) -> str:
    text = value if isinstance(value, str) else json.dumps(value, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _record_parts(record: dict) -> dict[str, str]:
    record = json.loads(json.dumps(record))
    record.pop("timings", None)
    prov = record.get("provenance", {})
    prov.pop("date", None)
    prov.pop("git", None)
    for curve in [(record.get("training") or {}).get("curve") or [],
                  *[m.get("curve") or [] for m in (record.get("training") or {}).get("models", [])]]:
        for point in curve:
            point.pop("seconds", None)
    for model in (record.get("training") or {}).get("models", []):
        model.pop("train_seconds", None)
    _drop_build_times(record.get("dataset", {}).get("source"))
    return {key: _digest(value) for key, value in sorted(record.items())}


def _drop_build_times(source) -> None:
    """The twin's build times and ingestion dates: a twin built anew has others."""
    if isinstance(source, dict):
        for key in ("seconds", "ingest_s", "ingested"):
            source.pop(key, None)
        for value in source.values():
            _drop_build_times(value)


def digests(work: Path) -> dict:
    """{record file: {top-level key: digest}, report file: digest}. A record is compared as
    `results.load` reads it, its detail files merged in, so what is compared is its content, not
    the layout its schema version gives it on disk."""
    from vinebench import results

    out: dict = {}
    for path in sorted((work / "results").rglob("*.json")):
        record = results.load(path)
        record.pop("schema_version")
        out[str(path.relative_to(work / "results"))] = _record_parts(record)
    for path in sorted((work / "report").rglob("*")):
        if path.suffix in (".md", ".csv"):
            text = _CHANGING.sub("-", path.read_text())
            out[f"report/{path.relative_to(work / 'report')}"] = _digest(text)
    return out
