"""The dataset store: an index table of sampled scans plus the scans as float32 arrays.

Layout of a store folder::

    store.json                 the commit point: schema, dataset, fingerprint, index file name
    index-<hash>.csv           one row per scan (INDEX_COLUMNS)
    scans/<run>-<hash>.npy     float32 (points, 4) arrays (x, y, z, intensity), one per run

Writers add files under new, content-named paths and then replace store.json in one rename, so a
reader sees the store as it was before a write or after it, never in between.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import struct
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vinebench.atomic import TMP_MARK, atomic_write_bytes, atomic_write_text
from vinebench.errors import DataError
from vinebench.hashing import array_hash

STORE_SCHEMA = 1
STORE_FILE = "store.json"

# Columns of the index table, in order. `path` is relative to the store; `start` and `count` locate
# the scan's points inside that file; `sha` is the content hash of the scan's points.
INDEX_COLUMNS: tuple[str, ...] = (
    "scan_id", "dataset", "site", "section", "campaign", "date", "month", "run", "sensor",
    "timestamp", "easting", "northing", "utm_zone", "fix_status", "path", "start", "count", "sha",
)
RUN_KEY_COLUMNS = ("site", "section", "campaign", "run", "sensor")
_DTYPES = {
    "scan_id": str, "dataset": str, "site": str, "section": str, "campaign": str, "date": str,
    "month": int, "run": str, "sensor": str, "timestamp": float, "easting": float,
    "northing": float, "utm_zone": int, "fix_status": int, "path": str, "start": int,
    "count": int, "sha": str,
}


def run_key(site: str, section: str, campaign: str, run: str, sensor: str) -> str:
    """The name of one run (one traversal by one sensor) inside a store."""
    raw = "_".join((site, section, campaign, run, sensor))
    return re.sub(r"[^A-Za-z0-9.-]+", "_", raw)


@dataclass(frozen=True)
class RunData:
    """One run to write: its scans' metadata rows (INDEX_COLUMNS minus the storage ones) and clouds."""

    rows: pd.DataFrame
    clouds: Sequence[np.ndarray]


class DatasetStore:
    """A read-only view of a store folder."""

    def __init__(self, root: Path, meta: dict, table: pd.DataFrame):
        self.root = root
        self.meta = meta
        self.table = table
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def dataset(self) -> str:
        return self.meta["dataset"]

    @property
    def fingerprint(self) -> str:
        return self.meta["fingerprint"]

    @property
    def synthetic(self) -> bool:
        return bool(self.meta.get("synthetic", False))

    @classmethod
    def open(cls, root: Path | str) -> "DatasetStore":
        root = Path(root)
        if not root.exists():
            raise DataError(f"data folder {root} does not exist: pass --data with a dataset store "
                            "(made by `vinebench data ingest`), or leave --data out to use the default")
        meta_path = root / STORE_FILE
        if not meta_path.is_file():
            if root.is_dir() and not any(root.iterdir()):
                raise DataError(f"data folder {root} is empty: ingest data into it with "
                                "`vinebench data ingest ... --out {root}`")
            raise DataError(f"{root} is not a dataset store (no {STORE_FILE}): make one with "
                            "`vinebench data ingest ... --out DIR`")
        try:
            meta = json.loads(meta_path.read_text())
            index_name = meta["index"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise DataError(f"{meta_path} is unreadable ({exc}): re-create the store with "
                            "`vinebench data ingest`") from None
        if meta.get("schema") != STORE_SCHEMA:
            raise DataError(f"{meta_path} has store schema {meta.get('schema')!r}, this vinebench "
                            f"reads schema {STORE_SCHEMA}: re-ingest the data")
        index_path = root / index_name
        try:
            table = pd.read_csv(index_path, dtype={k: v for k, v in _DTYPES.items() if v is str},
                                keep_default_na=False)
        except (OSError, pd.errors.ParserError) as exc:
            raise DataError(f"index {index_path} is unreadable ({exc}): re-create the store") from None
        missing = [c for c in INDEX_COLUMNS if c not in table.columns]
        if missing:
            raise DataError(f"index {index_path} lacks columns {missing}: re-create the store")
        if table.empty:
            raise DataError(f"dataset store {root} holds no scans: ingest data into it first")
        table = table.astype({k: v for k, v in _DTYPES.items() if v is not str})
        return cls(root, meta, table.reset_index(drop=True))

    def cloud(self, row: int) -> np.ndarray:
        """The points of scan `row` of the table, as an (N, 4) float32 array."""
        rec = self.table.iloc[row]
        arr = self._array(rec["path"])
        start, count = int(rec["start"]), int(rec["count"])
        if start + count > arr.shape[0]:
            raise DataError(f"scan {rec['scan_id']} points past the end of {self.root / rec['path']}:"
                            " the store is damaged; re-create it")
        return np.array(arr[start:start + count], dtype=np.float32)

    def clouds(self, rows: Iterable[int]) -> Iterator[np.ndarray]:
        for row in rows:
            yield self.cloud(int(row))

    def _array(self, rel: str) -> np.ndarray:
        if rel not in self._arrays:
            path = self.root / rel
            try:
                arr = np.load(path, mmap_mode="r")
            except (OSError, ValueError) as exc:
                raise DataError(f"scan file {path} is unreadable ({exc}): re-create the store") from None
            if arr.ndim != 2 or arr.shape[1] < 3:
                raise DataError(f"scan file {path} has shape {arr.shape}, expected (points, 4)")
            self._arrays[rel] = arr
        return self._arrays[rel]


def _fingerprint(index_bytes: bytes) -> str:
    # The index names every scan file by its content hash, so hashing it covers the scans too.
    return hashlib.sha256(index_bytes).hexdigest()[:32]


def write_store(root: Path | str, dataset: str, runs: Iterable[RunData], *, synthetic: bool = False,
                source: dict | Callable[[], dict] | None = None) -> DatasetStore:
    """Add runs to the store at `root` (created if absent); a run already there is replaced whole.

    `runs` may be a generator and each run's `clouds` a lazy sequence: runs are written one at a
    time and clouds are streamed to disk, so memory does not grow with the data. `source` (what the
    data was made from) may be a callable, asked after the last run was written. If anything fails
    (or the write is interrupted) the files this call wrote are removed and the store is as before.
    """
    root = Path(root)
    created = [p for p in (root / "scans", root, *root.parents) if not p.exists()][::-1]
    written: list[Path] = []
    try:
        (root / "scans").mkdir(parents=True, exist_ok=True)
        old_table = None
        old_meta: dict = {}
        if (root / STORE_FILE).is_file():
            old = DatasetStore.open(root)
            if old.dataset != dataset:
                raise DataError(f"store {root} holds dataset {old.dataset!r}, not {dataset!r}: "
                                "use another --out folder")
            old_table, old_meta = old.table, old.meta
        new_tables = []
        for run in runs:
            table, fresh = _write_run(root, dataset, run)
            new_tables.append(table)
            if fresh is not None:
                written.append(fresh)
        if not new_tables:
            raise DataError(f"nothing to write into {root}: no run has any scan left")
        new = pd.concat(new_tables, ignore_index=True)
        if old_table is not None:
            replaced = set(new["path"].map(_run_of_path))
            keep = old_table[~old_table["path"].map(_run_of_path).isin(replaced)]
            new = pd.concat([keep, new], ignore_index=True)
        new = new.sort_values(["site", "section", "campaign", "run", "sensor", "timestamp"],
                              kind="stable").reset_index(drop=True)
        if new["scan_id"].duplicated().any():
            dup = new.loc[new["scan_id"].duplicated(), "scan_id"].iloc[0]
            raise DataError(f"scan id {dup!r} occurs twice in {root}: each scan needs its own id")
        index_bytes = new[list(INDEX_COLUMNS)].to_csv(index=False).encode()
        fingerprint = _fingerprint(index_bytes)
        index_name = f"index-{fingerprint[:16]}.csv"
        if not (root / index_name).exists():
            written.append(root / index_name)
        atomic_write_bytes(root / index_name, index_bytes)
        if callable(source):
            source = source()
        meta = {
            "schema": STORE_SCHEMA,
            "dataset": dataset,
            "fingerprint": fingerprint,
            "index": index_name,
            "synthetic": bool(synthetic or old_meta.get("synthetic", False)),
            "scans": int(len(new)),
            "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "source": source if source is not None else old_meta.get("source", {}),
        }
        atomic_write_text(root / STORE_FILE, json.dumps(meta, indent=2) + "\n")  # the commit
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        for path in reversed(created):
            try:
                path.rmdir()
            except OSError:
                pass
        raise
    _collect_garbage(root, index_name, set(new["path"]))
    return DatasetStore.open(root)


def _run_of_path(rel: str) -> str:
    return Path(rel).stem.rsplit("-", 1)[0]


_NPY_HEADER_SIZE = 128


def _npy_header(rows: int) -> bytes:
    """A .npy (version 1.0) header for a C-order float32 (rows, 4) array, always 128 bytes, so
    the data can be streamed before its length is known."""
    text = "{'descr': '<f4', 'fortran_order': False, 'shape': (%d, 4), }" % rows
    body = _NPY_HEADER_SIZE - 10
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", body) + (text.ljust(body - 1) + "\n").encode()


def _as_xyzi(cloud) -> np.ndarray:
    c = np.asarray(cloud, dtype=np.float32)
    if c.ndim != 2:
        c = c.reshape(len(c), -1) if c.size else np.zeros((len(c), 4), np.float32)
    c = c[:, :4]
    if c.shape[1] < 4:
        c = np.pad(c, ((0, 0), (0, 4 - c.shape[1])))
    return np.ascontiguousarray(c, dtype="<f4")


def _write_run(root: Path, dataset: str, run: RunData) -> tuple[pd.DataFrame, Path | None]:
    """Stream one run's clouds into scans/<run>-<hash>.npy; returns its index rows and the file
    when this call created it (None when identical content was already there)."""
    rows = run.rows.reset_index(drop=True).copy()
    if len(rows) != len(run.clouds):
        raise ValueError(f"{len(rows)} rows but {len(run.clouds)} clouds")
    keys = {tuple(r) for r in rows[list(RUN_KEY_COLUMNS)].itertuples(index=False)}
    if len(keys) != 1:
        raise ValueError(f"a run must have one (site, section, campaign, run, sensor), got {keys}")
    name = run_key(*keys.pop())
    counts: list[int] = []
    shas: list[str] = []
    content = hashlib.blake2b(digest_size=8)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{name}{TMP_MARK}", suffix=".npy", dir=root / "scans")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(b"\0" * _NPY_HEADER_SIZE)
            for cloud in run.clouds:
                c = _as_xyzi(cloud)
                sha = array_hash(c)
                counts.append(len(c))
                shas.append(sha)
                content.update(f"{sha}:{len(c)};".encode())
                if c.size:
                    f.write(memoryview(c).cast("B"))
            f.seek(0)
            f.write(_npy_header(int(sum(counts))))
            f.flush()
            os.fsync(f.fileno())
        rel = f"scans/{name}-{content.hexdigest()}.npy"
        target = root / rel
        fresh = None
        if target.exists():
            tmp.unlink()
        else:
            os.replace(tmp, target)
            fresh = target
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    counts_arr = np.asarray(counts, dtype=np.int64)
    rows["dataset"] = dataset
    rows["path"] = rel
    rows["start"] = np.concatenate([[0], np.cumsum(counts_arr)[:-1]]).astype(np.int64)
    rows["count"] = counts_arr
    rows["sha"] = shas
    missing = [c for c in INDEX_COLUMNS if c not in rows.columns]
    if missing:
        if fresh is not None:
            fresh.unlink(missing_ok=True)
        raise ValueError(f"run {name} rows lack columns {missing}")
    return rows[list(INDEX_COLUMNS)], fresh


def _collect_garbage(root: Path, index_name: str, paths: set[str]) -> None:
    for f in root.glob("index-*.csv"):
        if f.name != index_name:
            f.unlink(missing_ok=True)
    for f in (root / "scans").iterdir():
        if f"scans/{f.name}" not in paths and TMP_MARK not in f.name:
            f.unlink(missing_ok=True)
