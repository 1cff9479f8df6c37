"""The dataset store: an index table of sampled scans plus the scans, compactly encoded.

Layout of a store folder::

    store.json                 the commit point: schema, dataset, fingerprint, index file name
    index-<hash>.csv           one row per scan (index_columns(schema))
    scans/<run>-<hash>.npy     the points of one run: x, y, z, intensity of each point
    .lock                      held by the one process writing the store (vinebench.data.store_write)

How scan files hold points depends on the store's schema (vinebench.data.scan_codec): schema 2, which
every write makes, keeps x, y, z as int16 counts of a per-file coordinate step of 1, 2, 4 ... mm (the
index's `step_mm`) and intensity as float16, 8 bytes a point; schema 1 (stores written before) keeps
four float32, 16 bytes a point. Either way `cloud()` returns an (N, 4) float32 array.

What a store guarantees:
- one writer at a time: writers hold the store's lock; a second one waits for it;
- readers see one consistent version: writers add files under new, content-named paths and then
  replace store.json in one rename; a reader reads store.json, the index it names, and opens
  every scan file of that version before it returns, so a later write that replaces or deletes
  those files does not change what it reads;
- verified reads: opening checks the index against the fingerprint in store.json, and each scan
  file's size against the index; every scan read is checked against its checksum (`sha`), which
  covers the points as stored (and, in schema 2, their step, which the fingerprint covers too);
- `verify_store` checks a whole store and lists every damaged file (`vinebench data verify`).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from vinebench.data import scan_codec
from vinebench.data.scan_codec import FORMATS, ScanFormat
from vinebench.errors import DataError
from vinebench.hashing import array_hash
from vinebench.paths import cache_dir

STORE_SCHEMA = 2              # what every write makes
READ_SCHEMAS = (1, 2)         # what opens
STORE_FILE = "store.json"
LOCK_FILE = ".lock"
_OPEN_TRIES = 5        # a reader that meets files a concurrent writer just removed starts over

# Columns of the index table, in order. `path` is relative to the store; `start` and `count` locate
# the scan's points inside that file; `sha` is the checksum of the scan's points as stored;
# `step_mm` (schema 2) is the coordinate step of the scan's file.
INDEX_COLUMNS_V1: tuple[str, ...] = (
    "scan_id", "dataset", "site", "section", "campaign", "date", "month", "run", "sensor",
    "timestamp", "easting", "northing", "utm_zone", "fix_status", "path", "start", "count", "sha",
)
INDEX_COLUMNS: tuple[str, ...] = INDEX_COLUMNS_V1 + ("step_mm",)
RUN_KEY_COLUMNS = ("site", "section", "campaign", "run", "sensor")
_DTYPES = {
    "scan_id": str, "dataset": str, "site": str, "section": str, "campaign": str, "date": str,
    "month": int, "run": str, "sensor": str, "timestamp": float, "easting": float,
    "northing": float, "utm_zone": int, "fix_status": int, "path": str, "start": int,
    "count": int, "sha": str, "step_mm": int,
}


def index_columns(schema: int) -> tuple[str, ...]:
    """The index columns of a store of schema `schema`."""
    return INDEX_COLUMNS_V1 if schema == 1 else INDEX_COLUMNS


def run_key(site: str, section: str, campaign: str, run: str, sensor: str) -> str:
    """The name of one run (one traversal by one sensor) inside a store."""
    raw = "_".join((site, section, campaign, run, sensor))
    return re.sub(r"[^A-Za-z0-9.-]+", "_", raw)


def checksum(stored: np.ndarray, schema: int, step_mm: int = 0) -> str:
    """The checksum (`sha`) of one scan's points as a store of `schema` holds them."""
    if schema == 1:
        return array_hash(np.asarray(stored, dtype="<f4"))
    return scan_codec.scan_hash(stored, step_mm)


def fingerprint_of(index_bytes: bytes) -> str:
    # The index names every scan file by its content hash and holds every scan's checksum, so
    # hashing it covers the scans too.
    return hashlib.sha256(index_bytes).hexdigest()[:32]


class _Gone(Exception):
    """A file of the version being opened was removed meanwhile by a writer."""


class DatasetStore:
    """A read-only view of one version of a store folder (see the module doc)."""

    def __init__(self, root: Path, meta: dict, table: pd.DataFrame, arrays: dict[str, np.ndarray],
                 verify: bool = True, file_stats: dict[str, os.stat_result] | None = None,
                 index_bytes: bytes | None = None):
        self.root = root
        self.meta = meta
        self.table = table
        self.verify = verify
        self._arrays = arrays
        self.file_stats = file_stats or {}  # each scan file's os.stat as it was opened
        self._index_bytes = index_bytes     # the index as the store holds it (for for_sensors)

    @property
    def dataset(self) -> str:
        return self.meta["dataset"]

    @property
    def fingerprint(self) -> str:
        return self.meta["fingerprint"]

    @property
    def synthetic(self) -> bool:
        return bool(self.meta.get("synthetic", False))

    @property
    def schema(self) -> int:
        return int(self.meta["schema"])

    @property
    def sensors(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.table["sensor"])))

    def for_sensors(self, sensors: Iterable[str]) -> "DatasetStore":
        """This store seen as a store of only the scans of `sensors`: those rows of the index,
        their scan files, and the fingerprint that a store holding just them has (the index is
        sorted, so its rows of those sensors are, byte for byte, such a store's index). A record
        made on one sensor's scans thus keys the same data whether or not the store also holds
        another sensor's. Itself when it holds no other sensor's scans, or none of these (the
        protocol that asked then says what is missing)."""
        held = set(self.table["sensor"])
        wanted = held & set(sensors)
        if not wanted or wanted == held:
            return self
        keep = self.table["sensor"].isin(wanted).to_numpy()
        lines = self._index_bytes.split(b"\n")
        header, rows = lines[0], lines[1:1 + len(keep)]
        if len(rows) != len(keep) or lines[1 + len(keep):] not in ([], [b""]):
            raise DataError(f"the index of store {self.root} does not hold one line per scan: "
                            "the store is damaged; re-create it")
        part_bytes = b"\n".join([header] + [r for r, k in zip(rows, keep) if k] + [b""])
        table = self.table[keep].reset_index(drop=True)
        paths = set(table["path"])
        meta = {**self.meta, "fingerprint": fingerprint_of(part_bytes), "scans": int(len(table)),
                "whole_store_fingerprint": self.fingerprint}
        return DatasetStore(self.root, meta, table,
                            {k: v for k, v in self._arrays.items() if k in paths}, self.verify,
                            {k: v for k, v in self.file_stats.items() if k in paths}, part_bytes)

    @classmethod
    def open(cls, root: Path | str, *, verify: bool = True) -> "DatasetStore":
        """Open the store's current version. `verify=False` skips the per-scan checksums of
        `cloud()` (the index and file sizes are checked regardless)."""
        root = Path(root)
        _check_folder(root)
        for _ in range(_OPEN_TRIES):
            try:
                meta, data = _read_index_bytes(root)
                table = parse_index(data, root / meta["index"], root, meta["schema"])
                stats: dict[str, os.stat_result] = {}
                arrays = _open_scan_files(root, table, meta["schema"], stats)
                return cls(root, meta, table, arrays, verify, stats, data)
            except _Gone:
                continue
        raise DataError(f"dataset store {root} kept changing while it was opened: another "
                        "process is writing it; try again when it is done")

    def cloud(self, row: int) -> np.ndarray:
        """The points of scan `row` of the table, as an (N, 4) float32 array, checked against
        the scan's checksum."""
        rec = self.table.iloc[row]
        arr = self._arrays[rec["path"]]
        start, count = int(rec["start"]), int(rec["count"])
        # A verified read checks and decodes one copy; an unverified one decodes the mapped file.
        stored = arr[start:start + count]
        if self.schema == 1:
            stored = np.array(stored)
        elif self.verify:
            stored = scan_codec.copy(stored)
        step = int(rec["step_mm"]) if self.schema != 1 else 0
        if self.verify and checksum(stored, self.schema, step) != rec["sha"]:
            raise DataError(f"scan {rec['scan_id']} in {self.root / rec['path']} does not match "
                            f"its checksum: the file is damaged; `vinebench data verify "
                            f"{self.root}` lists every damaged file: {self.damage_fix()}")
        return stored if self.schema == 1 else scan_codec.decode(stored, step)

    def damage_fix(self) -> str:
        """What to do about a damaged scan file of this store."""
        return damage_fix(self.root, self.synthetic)

    def clouds(self, rows: Iterable[int]) -> Iterator[np.ndarray]:
        for row in rows:
            yield self.cloud(int(row))


def _check_folder(root: Path) -> None:
    if not root.exists():
        raise DataError(f"data folder {root} does not exist: check the path (dataset stores are "
                        "made by `vinebench data ingest` or `vinebench data synth`)")
    if not root.is_dir():
        raise DataError(f"{root} is a file, not a dataset store folder")
    if not (root / STORE_FILE).is_file():
        if not any(p for p in root.iterdir() if not p.name.startswith(".")):
            raise DataError(f"data folder {root} is empty: ingest data into it with "
                            f"`vinebench data ingest ... --out {root}`")
        raise DataError(f"{root} is not a dataset store (no {STORE_FILE}): make one with "
                        "`vinebench data ingest ... --out DIR`")


def read_meta(root: Path) -> dict:
    """store.json of the store at `root`, checked for what every reader needs."""
    meta_path = root / STORE_FILE
    try:
        meta = json.loads(meta_path.read_text())
        index_name, fingerprint = meta["index"], meta["fingerprint"]
    except FileNotFoundError:
        raise _Gone() from None
    except OSError as exc:
        raise DataError(f"{meta_path} cannot be read ({exc.strerror}): check its permissions") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise DataError(f"{meta_path} is unreadable ({exc}): re-create the store with "
                        "`vinebench data ingest`") from None
    if meta.get("schema") not in READ_SCHEMAS:
        raise DataError(f"{meta_path} has store schema {meta.get('schema')!r}, this vinebench "
                        f"reads schemas {', '.join(map(str, READ_SCHEMAS))}: re-ingest the data "
                        "(or use the vinebench that wrote it)")
    if not isinstance(index_name, str) or "/" in index_name or not isinstance(fingerprint, str):
        raise DataError(f"{meta_path} names no valid index: re-create the store")
    return meta


def read_index(root: Path) -> tuple[dict, pd.DataFrame]:
    """(store.json, index table) of the store's current version, the index verified against
    the fingerprint that store.json records."""
    meta, data = _read_index_bytes(root)
    return meta, parse_index(data, root / meta["index"], root, meta["schema"])


def _read_index_bytes(root: Path) -> tuple[dict, bytes]:
    """(store.json, the index file's bytes), verified against the recorded fingerprint."""
    meta = read_meta(root)
    index_path = root / meta["index"]
    try:
        data = index_path.read_bytes()
    except FileNotFoundError:
        if _committed_index(root) != meta["index"]:
            raise _Gone() from None  # a writer committed a new version meanwhile
        raise DataError(f"index {index_path} named by {root / STORE_FILE} is missing: restore it or "
                        "re-create the store") from None
    except OSError as exc:
        raise DataError(f"index {index_path} cannot be read ({exc.strerror}): check its "
                        "permissions") from None
    actual = fingerprint_of(data)
    if actual != meta["fingerprint"]:
        raise DataError(f"index {index_path} does not match the fingerprint recorded in "
                        f"{root / STORE_FILE} ({where_they_differ(actual, meta['fingerprint'])}): "
                        "the file is damaged or was changed; restore it or re-create the store "
                        f"(`vinebench data verify {root}` checks the whole store)")
    return meta, data


def where_they_differ(actual: str, recorded: str) -> str:
    """Two hex digests side by side, from the first digit where they differ."""
    at = next((i for i, (a, b) in enumerate(zip(actual, recorded)) if a != b),
              min(len(actual), len(recorded)))
    return (f"its content hashes to {actual}, the record says {recorded}: they differ from "
            f"digit {at + 1} on, ...{actual[at:at + 8]} against ...{recorded[at:at + 8]}")


def _committed_index(root: Path) -> str | None:
    try:
        return json.loads((root / STORE_FILE).read_text()).get("index")
    except (OSError, ValueError, AttributeError):
        return None


def parse_index(data: bytes, index_path: Path, root: Path, schema: int) -> pd.DataFrame:
    """The index table of a store of schema `schema`, checked for its columns and types."""
    try:
        table = pd.read_csv(io.BytesIO(data), dtype={k: v for k, v in _DTYPES.items() if v is str},
                            keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DataError(f"index {index_path} is unreadable ({exc}): re-create the store") from None
    columns = index_columns(schema)
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise DataError(f"index {index_path} lacks columns {missing}: re-create the store")
    if table.empty:
        raise DataError(f"dataset store {root} holds no scans: ingest data into it first")
    try:
        table = table.astype({k: v for k, v in _DTYPES.items() if v is not str and k in columns})
    except (TypeError, ValueError) as exc:
        raise DataError(f"index {index_path} holds a value of the wrong type ({exc}): re-create "
                        "the store") from None
    if schema != 1:
        _check_steps(table, index_path)
    return table.reset_index(drop=True)


def _check_steps(table: pd.DataFrame, index_path: Path) -> None:
    """Each scan file has one coordinate step, a power of two millimetres."""
    steps = table["step_mm"].to_numpy()
    bad = (steps < 1) | (steps > scan_codec.MAX_STEP_MM) | ((steps & (steps - 1)) != 0)
    if bad.any():
        raise DataError(f"index {index_path} gives scan {table['scan_id'][bad].iloc[0]} a "
                        f"coordinate step of {steps[bad][0]} mm, not a power of two: the index is "
                        "damaged; re-create the store")
    per_file = table.groupby("path")["step_mm"].nunique()
    if (per_file > 1).any():
        raise DataError(f"index {index_path} gives scan file {per_file.index[per_file > 1][0]} "
                        "several coordinate steps: the index is damaged; re-create the store")


def expected_points(table: pd.DataFrame) -> dict[str, int]:
    """Points each scan file of the table must hold."""
    return {k: int(v) for k, v in table.groupby("path")["count"].sum().items()}


def scan_format(schema: int) -> ScanFormat:
    return FORMATS[schema]


def damage_fix(root: Path, synthetic: bool) -> str:
    """What to do about damaged scan files of the store at `root`: a twin in the cache is built
    anew, a copy of one is replaced, an ingested store re-ingests the runs they hold."""
    if synthetic and _inside(root, cache_dir() / "synth"):
        return f"delete {root} and the synthetic twin is built anew"
    if synthetic:
        return (f"replace {root} by a fresh copy of the twin, or build one with "
                "`vinebench data synth`")
    return "re-ingest the runs they hold"


def _inside(path: Path, folder: Path) -> bool:
    try:
        return Path(folder).resolve() in Path(path).resolve().parents
    except OSError:
        return False


def _open_scan_files(root: Path, table: pd.DataFrame, schema: int,
                     stats: dict[str, os.stat_result]) -> dict[str, np.ndarray]:
    """Every scan file of the table, memory-mapped (so it stays readable even if a writer
    deletes it later), checked to hold the points the index says; `stats` gets each one's
    os.stat."""
    fmt = scan_format(schema)
    arrays = {}
    for rel, points in expected_points(table).items():
        path = root / rel
        try:
            arr = np.load(path, mmap_mode="r")
        except FileNotFoundError:
            raise _Gone() from None
        except PermissionError as exc:
            raise DataError(f"scan file {path} cannot be read ({exc.strerror}): check its "
                            "permissions (and those of the folders above it)") from None
        except (OSError, ValueError) as exc:
            raise DataError(f"scan file {path} is unreadable ({exc}): re-create the store") from None
        problem = fmt.shape_problem(arr)
        if problem is not None:
            raise DataError(f"scan file {path} {problem} (store schema {schema}): re-create the "
                            "store")
        stats[rel] = path.stat()
        if arr.shape[0] != points or stats[rel].st_size != fmt.file_size(points):
            raise DataError(f"scan file {path} holds {arr.shape[0]} points where the index says "
                            f"{points}: the file is damaged; re-ingest its run or re-create the store")
        arrays[rel] = arr
    return arrays
