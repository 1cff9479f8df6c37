"""What a report reads: every result record and `bench latency` output under the results folders.

A file that is neither (malformed JSON, a foreign document, a damaged record) is set aside with
its name and the reason, and the report goes on without it. The `regression/` folder of a results
folder holds the baselines of `vinebench check` (tiny twins, smoke training): not standings, so
the report leaves it out. Every record keeps the name of the
file it came from, so two records of the same cell are told apart, never merged.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from vinebench import results
from vinebench.hashing import config_hash
from vinebench.errors import RecordError

# Record fields that name a learned method's training recipe, in the order they are looked up.
RECIPE_FIELDS = (("method", "recipe"), ("training", "recipe"))
REGRESSION_FOLDER = "regression"  # vinebench.regression.grid.BASELINES, inside a results folder
PAPER_RECIPE = "paper"


@dataclass(frozen=True)
class Entry:
    """One record, numbered for the report (`#key`), with the file it came from."""

    key: int
    source: str  # "<results folder name>/<path inside it>": never an absolute path
    record: dict

    @property
    def spec(self) -> str:
        return self.record["method"]["spec"]

    @property
    def method(self) -> str:
        return self.record["method"]["name"]

    @property
    def variant(self) -> str:
        """What the record's file name adds to the method spec: `-seed<S>` or `-epochs<N>` for a
        cell trained otherwise than by its recipe (vinebench.runner.record_tag), else empty."""
        stem = PurePosixPath(self.source).name.removesuffix(".json")
        return stem[len(self.spec):] if stem.startswith(self.spec) else ""

    @property
    def protocol(self) -> str:
        return self.record["protocol"]["name"]

    @property
    def dataset(self) -> str:
        return self.record["dataset"]["name"]

    @property
    def sensor(self) -> str:
        return str((self.record["protocol"].get("config") or {}).get("sensor") or "-")

    @property
    def family(self) -> str:
        return str(self.record["protocol"].get("kind") or "-")

    @property
    def synthetic(self) -> bool:
        return bool(self.record["dataset"]["synthetic"])

    @property
    def learned(self) -> bool:
        return self.record["method"].get("kind") == "learned"

    @property
    def recipe(self) -> str | None:
        """The training recipe of a learned method ('unknown' when the record names none);
        None for a method that is not trained."""
        for section, key in RECIPE_FIELDS:
            value = (self.record.get(section) or {}).get(key)
            if isinstance(value, str) and value:
                return value
        return "unknown" if self.learned else None

    @property
    def ref(self) -> str:
        return f"#{self.key}"

    @property
    def slug(self) -> str:
        """A name for this record's files that stays the same when other records come or go."""
        return config_hash(self.source, 8)

    def notes(self) -> list[str]:
        """What a reader must know before comparing this record's numbers with the paper's."""
        out = []
        if self.synthetic:
            out.append("synthetic twin")
        if self.recipe is not None and self.recipe != PAPER_RECIPE:
            out.append(f"recipe {self.recipe}")
        return out


@dataclass(frozen=True)
class LatencyRun:
    """One `vinebench bench latency` output file."""

    source: str
    rows: tuple[dict, ...]


@dataclass(frozen=True)
class Skipped:
    source: str
    reason: str


@dataclass
class Inputs:
    entries: list[Entry] = field(default_factory=list)
    latency: list[LatencyRun] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)


def source_names(folders: list[Path]) -> list[str]:
    """A short name for each results folder (its own name; a number added where two share one)."""
    names = []
    for folder in folders:
        base = Path(folder).resolve().name or "results"
        name, n = base, 2
        while name in names:
            name, n = f"{base}~{n}", n + 1
        names.append(name)
    return names


def collect(folders: list[Path]) -> Inputs:
    """The records and latency runs under `folders` (missing folders hold nothing)."""
    found = Inputs()
    records: list[tuple[str, dict]] = []
    for folder, name in zip(folders, source_names(folders)):
        folder = Path(folder)
        if not folder.is_dir():
            continue

        def label(path: Path) -> str:
            return f"{name}/{path.relative_to(folder).as_posix()}"

        def not_a_record(path: Path, exc: RecordError) -> None:
            doc = _benchmark_doc(path)
            if doc is None:
                found.skipped.append(Skipped(label(path), _relabelled(str(exc), path, label(path))))
            elif doc.get("benchmark") == "latency":
                run = _latency_run(label(path), doc)
                if isinstance(run, LatencyRun):
                    found.latency.append(run)
                else:
                    found.skipped.append(run)

        for path, record in results.iter_records(folder, on_error=not_a_record):
            if path.relative_to(folder).parts[0] != REGRESSION_FOLDER:
                records.append((label(path), record))
    records.sort(key=lambda r: (r[1]["protocol"]["name"], r[1]["method"]["spec"], r[0]))
    found.entries = [Entry(i + 1, source, record) for i, (source, record) in enumerate(records)]
    return found


def _relabelled(message: str, path: Path, label: str) -> str:
    """`message` about record `path` (and its sidecar), naming both as the report labels them."""
    sidecar = str(path.with_name(f"{path.stem}{results.DETAIL_MARK}"))
    return (message.replace(sidecar, label[:-len(path.name)] + f"{path.stem}{results.DETAIL_MARK}")
            .replace(str(path), label))


def _benchmark_doc(path: Path) -> dict | None:
    """The file's JSON when it is the output of a `vinebench bench` benchmark."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if isinstance(doc, dict) and isinstance(doc.get("benchmark"), str) and "rows" in doc:
        return doc
    return None


def _latency_run(source: str, doc: dict) -> LatencyRun | Skipped:
    rows = doc.get("rows")
    need = {"method": str, "points": int, "median_ms": (int, float)}
    if not isinstance(rows, list) or not rows or not all(
            isinstance(r, dict) and all(isinstance(r.get(k), t) for k, t in need.items())
            for r in rows):
        return Skipped(source, "a bench latency file whose rows lack method, points or median_ms: "
                               "rerun `vinebench bench latency`")
    return LatencyRun(source, tuple(rows))
