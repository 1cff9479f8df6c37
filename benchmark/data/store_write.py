"""Writing a dataset store: runs streamed into content-named scan files, then one commit.

Every write holds the store's lock (`writing`), so writers take turns: a second ingest into the
same store waits for the first and then adds its runs to what the first committed. Files are
written under new, content-named paths and store.json is replaced in one rename (the commit), so a
reader sees the store before or after a write, never in between. After a commit the writer removes
what the new version no longer names (older indexes, replaced scan files, and the temporary files
of writers that were killed); readers of an older version keep their files open, so they are not
disturbed.

Every write makes store schema 2 (vinebench.data.scan_codec): a run's largest coordinate sets its
file's coordinate step, so unless the run brings it (`RunData.largest`, as the ingest's does) its
clouds are read twice, once for it and once to encode them. A store
of schema 1 (written by an older vinebench) is read but not written into: its runs go into a new
store (`check_writable`).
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
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vinebench.atomic import TMP_MARK, as_umask_allows, atomic_write_bytes, atomic_write_text
from vinebench.data import scan_codec
from vinebench.data.store import (INDEX_COLUMNS, LOCK_FILE, RUN_KEY_COLUMNS, STORE_FILE,
                                  STORE_SCHEMA, DatasetStore, fingerprint_of, read_index, run_key,
                                  scan_format)
from vinebench.errors import DataError, file_system_error
from vinebench.locks import exclusive, holding


@dataclass(frozen=True)
class RunData:
    """One run to write: its scans' metadata rows (INDEX_COLUMNS minus the storage ones) and clouds."""

    rows: pd.DataFrame
    clouds: Sequence[np.ndarray]
    largest: float | None = None  # the largest finite |coordinate| of the clouds, when known


@contextmanager
def writing(root: Path | str) -> Iterator[Path]:
    """Hold the writer lock of the store at `root` for the block (the folder is made if absent;
    if the block commits nothing into a store it made, the folder is removed again)."""
    root = Path(root)
    lock = root / LOCK_FILE
    if holding(lock):
        with exclusive(lock, ""):
            yield root
        return
    created = [p for p in (root, *root.parents) if not p.exists()][::-1]
    new_lock = not lock.exists()
    try:
        with ExitStack() as stack:
            try:
                root.mkdir(parents=True, exist_ok=True)
                stack.enter_context(exclusive(lock, f"store {root}, which another process is "
                                                    "writing"))
            except OSError as exc:
                raise file_system_error(exc, "write into the dataset store folder", root) from None
            try:
                yield root
            finally:
                if new_lock and not (root / STORE_FILE).exists():
                    lock.unlink(missing_ok=True)
    finally:
        _remove_uncommitted(created, root)


def _remove_uncommitted(created: list[Path], root: Path) -> None:
    """Remove the folders a write made for a store that still holds nothing committed."""
    if (root / STORE_FILE).exists():
        return
    for path in [root / "scans", *reversed(created)]:
        try:
            path.rmdir()
        except OSError:
            pass


def write_store(root: Path | str, dataset: str, runs: Iterable[RunData], *, synthetic: bool = False,
                source: dict | Callable[[], dict] | None = None,
                strays: list[str] | None = None) -> DatasetStore:
    """Add runs to the store at `root` (created if absent); a run already there is replaced whole.

    `runs` may be a generator and each run's `clouds` a lazy sequence that gives the same clouds
    each time it is read (it is read twice when the run has no `largest`, see the module doc): runs are written one at a time and
    clouds are streamed to disk, so memory does not grow with the data. `source` (what the
    data was made from) may be a callable, asked after the last run was written. If anything fails
    (or the write is interrupted) the files this call wrote are removed and the store is as before.
    After the commit, what the clean-up left (an entry of scans/ the store did not write, a file it
    could not remove) is added to `strays`, one phrase each.
    """
    root = Path(root)
    with writing(root):
        written: list[Path] = []
        try:
            index_name, paths = _write_version(root, dataset, runs, synthetic, source, written)
        except OSError as exc:
            _remove(written)
            raise file_system_error(exc, "write into the dataset store", root) from None
        except BaseException:
            _remove(written)
            raise
        left = _collect_garbage(root, index_name, paths)
    if strays is not None:
        strays.extend(left)
    return DatasetStore.open(root)


def _write_version(root: Path, dataset: str, runs: Iterable[RunData], synthetic: bool,
                   source: dict | Callable[[], dict] | None, written: list[Path]
                   ) -> tuple[str, set[str]]:
    """Write the runs and commit the new version; returns its index name and scan files."""
    (root / "scans").mkdir(exist_ok=True)
    old_table = None
    old_meta: dict = {}
    if (root / STORE_FILE).is_file():
        old_meta, old_table = read_index(root)
        check_writable(root, old_meta)
        if old_meta["dataset"] != dataset:
            raise DataError(f"store {root} holds dataset {old_meta['dataset']!r}, not {dataset!r}: "
                            "use another --out folder")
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
    fingerprint = fingerprint_of(index_bytes)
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
    atomic_write_text(root / STORE_FILE, json.dumps(meta, indent=2, allow_nan=False) + "\n")  # the commit
    return index_name, set(new["path"])


def check_writable(root: Path, meta: dict) -> None:
    """Refuse to add runs to a store of an older schema: its scans and the new ones would be held
    differently (the fix is a new store)."""
    if meta["schema"] == STORE_SCHEMA:
        return
    fix = (f"delete {root} and build the twin anew" if meta.get("synthetic") else
           f"ingest all its runs into a new store (--out NEW_FOLDER), then replace {root} by it")
    raise DataError(f"store {root} has schema {meta['schema']} (float32 scans, written by an older "
                    f"vinebench); this vinebench adds runs only to schema-{STORE_SCHEMA} stores: "
                    f"{fix}")


def update_meta(root: Path | str, change: Callable[[dict], dict]) -> None:
    """Replace store.json by `change(store.json)`, under the writer lock. What `change` may touch
    is what the fingerprint does not cover (source, synthetic); the rest is kept."""
    root = Path(root)
    with writing(root):
        meta, _ = read_index(root)
        fixed = {k: meta[k] for k in ("schema", "dataset", "fingerprint", "index", "scans")}
        atomic_write_text(root / STORE_FILE, json.dumps({**change(dict(meta)), **fixed}, allow_nan=False,
                                                         indent=2) + "\n")


def _remove(paths: list[Path]) -> None:
    for path in paths:
        path.unlink(missing_ok=True)


def _run_of_path(rel: str) -> str:
    return Path(rel).stem.rsplit("-", 1)[0]


def npy_header(rows: int) -> bytes:
    """A .npy (version 1.0) header for a schema-2 scan file of `rows` points, always of the same
    size, so the data can be streamed before its length is known."""
    text = "{'descr': %r, 'fortran_order': False, 'shape': (%d,), }" % (
        scan_codec.POINT_DTYPE.descr, rows)
    body = scan_format(STORE_SCHEMA).header_size - 10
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
    step = _run_step(run, name)
    counts: list[int] = []
    shas: list[str] = []
    content = hashlib.blake2b(digest_size=8)
    content.update(f"step {step} mm;".encode())
    fd, tmp_name = tempfile.mkstemp(prefix=f".{name}{TMP_MARK}", suffix=".npy", dir=root / "scans")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(b"\0" * scan_format(STORE_SCHEMA).header_size)
            for cloud in run.clouds:
                stored = scan_codec.encode(_as_xyzi(cloud), step)
                sha = scan_codec.scan_hash(stored, step)
                counts.append(len(stored))
                shas.append(sha)
                content.update(f"{sha}:{len(stored)};".encode())
                if stored.size:
                    f.write(memoryview(stored).cast("B"))
            if len(counts) != len(rows):
                raise ValueError(f"{len(rows)} rows but the second pass gave {len(counts)} clouds")
            f.seek(0)
            f.write(npy_header(int(sum(counts))))
            f.flush()
            os.fsync(f.fileno())
        rel = f"scans/{name}-{content.hexdigest()}.npy"
        target = root / rel
        fresh = None
        if target.exists():
            tmp.unlink()
        else:
            as_umask_allows(tmp)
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
    rows["step_mm"] = step
    missing = [c for c in INDEX_COLUMNS if c not in rows.columns]
    if missing:
        if fresh is not None:
            fresh.unlink(missing_ok=True)
        raise ValueError(f"run {name} rows lack columns {missing}")
    return rows[list(INDEX_COLUMNS)], fresh


def _run_step(run: RunData, name: str) -> int:
    """The coordinate step (mm) of a run's file, from its largest coordinate (a first pass over its
    clouds when the run does not bring it)."""
    largest = run.largest
    if largest is None:
        largest = max((scan_codec.largest_coordinate(_as_xyzi(c)) for c in run.clouds), default=0.0)
    try:
        return scan_codec.step_for(largest)
    except ValueError as exc:
        raise DataError(f"run {name}: {exc}: remove such points before writing it") from None


_WRITTEN_INDEX = re.compile(r"index-[0-9a-f]{16}\.csv")
_WRITTEN_SCANS = re.compile(r"[A-Za-z0-9._-]+-[0-9a-f]{16}\.npy")
_WRITTEN_TEMP = re.compile(r"\..+" + re.escape(TMP_MARK) + r"[A-Za-z0-9_]+(\.npy)?")


def written_by_a_store(path: Path, in_scans: bool) -> bool:
    """Whether `path`, a file in a store's root or (`in_scans`) its scans/ folder, has a name a
    store write gives: an index, a scan file, or a writer's temporary file."""
    patterns = (_WRITTEN_SCANS, _WRITTEN_TEMP) if in_scans else (_WRITTEN_INDEX, _WRITTEN_TEMP)
    return Path(path).is_file() and any(p.fullmatch(Path(path).name) for p in patterns)


def _collect_garbage(root: Path, index_name: str, paths: set[str]) -> list[str]:
    """Remove what the committed version does not name and the store wrote (older indexes,
    replaced scan files, the temporary files of writers that were killed: the lock is held, so
    no other writer is at work), each told by its exact name. Anything else in scans/ is left
    alone; what was left, or could not be removed, is returned, one phrase each."""
    strays: list[str] = []
    remove = [f for f in _entries(root, strays)
              if f.name != index_name and written_by_a_store(f, False)]
    for f in _entries(root / "scans", strays):
        rel = f"scans/{f.name}"
        if rel in paths:
            continue
        if not written_by_a_store(f, True) or f.is_symlink():
            strays.append(f"{rel} is not a file the store wrote: left as it is")
            continue
        remove.append(f)
    for f in remove:
        try:
            f.unlink(missing_ok=True)
        except OSError as exc:
            strays.append(f"{f.relative_to(root).as_posix()} could not be removed ({exc.strerror})")
    return strays


def _entries(folder: Path, strays: list[str]) -> list[Path]:
    try:
        return sorted(folder.iterdir())
    except OSError as exc:
        strays.append(f"{folder} could not be listed ({exc.strerror})")
        return []
