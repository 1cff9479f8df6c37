"""`vinebench data verify STORE`: check a whole store and list every damaged file.

What is checked: store.json (readable, a schema this vinebench reads); the index it names (present,
equal to the recorded fingerprint, readable, with a valid coordinate step per scan file in schema 2);
every scan file the index names (present, an array of the store schema's layout and of the size the
index gives) and every scan in it against its checksum. Files the
store no longer names (left by a writer that was killed) are listed too; they are not damage, and
the next write removes them.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from vinebench.atomic import TMP_MARK
from vinebench.data.store_write import written_by_a_store
from vinebench.data.store import (STORE_FILE, checksum, damage_fix, expected_points,
                                  fingerprint_of, parse_index, read_meta, scan_format)
from vinebench.errors import DataError
from vinebench.progress import progress_bar


@dataclass
class Damage:
    file: str
    problem: str
    scans: int = 0  # scans of the file that cannot be used


@dataclass
class Verification:
    store: str
    fingerprint: str = ""
    scans: int = 0
    scans_checked: int = 0
    files: int = 0
    damaged: list[Damage] = field(default_factory=list)
    unreferenced: list[str] = field(default_factory=list)
    seconds: float = 0.0
    fix: str = ""  # what to do about the damaged files, when some are

    @property
    def ok(self) -> bool:
        return not self.damaged

    def to_dict(self) -> dict:
        return {**asdict(self), "ok": self.ok}


def verify_store(root: Path | str, quiet: bool = True) -> Verification:
    root = Path(root)
    t0 = time.perf_counter()
    out = Verification(str(root))
    if not (root / STORE_FILE).is_file():
        raise DataError(f"{root} is not a dataset store (no {STORE_FILE}): check the path")
    try:
        meta = read_meta(root)
    except DataError as exc:
        out.damaged.append(Damage(str(root / STORE_FILE), str(exc)))
        return _done(out, t0, {})
    out.fingerprint = meta["fingerprint"]
    index_path = root / meta["index"]
    try:
        data = index_path.read_bytes()
    except OSError as exc:
        out.damaged.append(Damage(str(index_path), f"cannot be read ({exc.strerror})"))
        return _done(out, t0, meta)
    mismatch = fingerprint_of(data) != meta["fingerprint"]
    try:
        table = parse_index(data, index_path, root, meta["schema"])
    except DataError as exc:
        why = f"does not match the fingerprint in store.json, and {exc}" if mismatch else str(exc)
        out.damaged.append(Damage(str(index_path), why))
        return _done(out, t0, meta)
    if mismatch:
        out.damaged.append(Damage(str(index_path), "does not match the fingerprint in store.json"))
    out.scans = len(table)
    wanted = expected_points(table)
    out.files = len(wanted)
    with progress_bar(len(table), f"verifying {root.name}", quiet, unit="scan") as advance:
        for rel, rows in table.groupby("path", sort=True):
            damage = check_file(root / rel, rows, wanted[rel], meta["schema"])
            out.scans_checked += len(rows)
            if damage is not None:
                out.damaged.append(damage)
            advance(len(rows))
    named = set(wanted) | {meta["index"], STORE_FILE}
    for path in sorted([*root.glob("index-*.csv"), *root.glob(f".*{TMP_MARK}*"),
                        *(root / "scans").glob("*")]):
        rel = path.relative_to(root).as_posix()
        if rel not in named and written_by_a_store(path, path.parent != root):
            out.unreferenced.append(rel)
    return _done(out, t0, meta)


def check_file(path: Path, rows, points: int, schema: int) -> Damage | None:
    fmt = scan_format(schema)
    try:
        arr = np.load(path, mmap_mode="r")
    except FileNotFoundError:
        return Damage(str(path), "is missing", len(rows))
    except (OSError, ValueError) as exc:
        return Damage(str(path), f"is unreadable ({exc})", len(rows))
    problem = fmt.shape_problem(arr)
    if problem is not None:
        return Damage(str(path), f"{problem} (store schema {schema})", len(rows))
    if arr.shape[0] != points or path.stat().st_size != fmt.file_size(points):
        return Damage(str(path), f"holds {arr.shape[0]} points where the index says {points}",
                      len(rows))
    steps = rows["step_mm"] if schema != 1 else [0] * len(rows)
    bad = [sid for sid, start, count, sha, step in zip(
        rows["scan_id"], rows["start"], rows["count"], rows["sha"], steps)
        if checksum(arr[start:start + count], schema, int(step)) != sha]
    if bad:
        return Damage(str(path), f"{len(bad)} of its {len(rows)} scans do not match their "
                                 f"checksums (first: {bad[0]})", len(bad))
    return None


def _done(out: Verification, t0: float, meta: dict) -> Verification:
    out.seconds = time.perf_counter() - t0
    if out.damaged:
        out.fix = _fix(Path(out.store), meta, out.damaged)
    return out


def _fix(root: Path, meta: dict, damaged: list[Damage]) -> str:
    """What to do about the damaged files: a twin is replaced as a whole (store.damage_fix);
    an ingested store re-ingests the runs of its damaged scan files, and restores a damaged
    index or store.json or is re-created."""
    if meta.get("synthetic"):
        return damage_fix(root, True)
    if all(Path(d.file).parent.name == "scans" for d in damaged):
        return "re-ingest the runs of the damaged scan files"
    return "restore the damaged index or store.json from a copy, or re-create the store"


def verification_text(v: Verification) -> str:
    from tabulate import tabulate

    if v.ok:
        lines = [f"store {v.store} is intact: {v.scans_checked} scans in {v.files} files match "
                 f"the index and fingerprint {v.fingerprint[:16]} ({v.seconds:.1f} s)"]
    else:
        lines = [f"store {v.store} is damaged: {len(v.damaged)} damaged file(s), "
                 f"{sum(d.scans for d in v.damaged)} unusable scan(s) of {v.scans}: {v.fix}", "",
                 tabulate([asdict(d) for d in v.damaged], headers="keys")]
    if v.unreferenced:
        lines += ["", f"{len(v.unreferenced)} file(s) the store no longer names (left by an "
                      "interrupted write; the next ingest removes them): "
                      + ", ".join(v.unreferenced[:5]) + (" ..." if len(v.unreferenced) > 5 else "")]
    return "\n".join(lines)
