"""Descriptor files computed outside vinebench, for `vinebench run --method precomputed`.

Accepted layouts, one descriptor per scan:
- `.npy`: a plain (N, D) numeric array, row i the descriptor of the i-th scan id listed by
  `vinebench export --format ids` for the same protocol and data;
- `.npz`: the arrays `ids` (N scan ids, strings) and `descriptors` (N, D); or one (D,) array per
  scan, named by its scan id;
- `.h5` / `.hdf5`: the same two layouts as datasets at the file's root.

Descriptors are read as float32; at a scale that would overflow or underflow a distance, all are
scaled by one power of two (which changes no ranking); NaN or infinite values, duplicate ids and
unequal lengths are refused with the first offender named. The file is read once, and its SHA-256 is that of the very
bytes the descriptors were parsed from.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vinebench.errors import DataError

SUFFIXES = (".npy", ".npz", ".h5", ".hdf5")
LAYOUTS = {"array": "a plain (N, D) array in the order of `vinebench export --format ids`",
           "ids+descriptors": "arrays `ids` and `descriptors`",
           "per-scan": "one (D,) array per scan, named by its scan id"}
_FIX = "see docs/interop.md, 'Descriptors computed elsewhere'"


@dataclass(frozen=True, eq=False)
class DescriptorFile:
    path: Path
    sha256: str
    layout: str                # a key of LAYOUTS
    ids: list[str] | None      # None for a plain array
    vectors: np.ndarray        # (N, D) float32, row i the descriptor of ids[i]

    @property
    def dim(self) -> int:
        return int(self.vectors.shape[1])

    def source(self) -> dict:
        """What a result record keeps of the file."""
        return {"origin": "external", "file": str(self.path), "sha256": self.sha256,
                "layout": self.layout, "scans": int(len(self.vectors)), "dim": self.dim}

    def for_scans(self, scan_ids: Sequence[str]) -> np.ndarray:
        """(len(scan_ids), D): the descriptors of exactly these scans, in their order. A scan the
        file lacks, or one it holds that is not among them, is refused, the first one named."""
        scan_ids = list(scan_ids)
        want = "one for each scan id that `vinebench export --format ids` lists for this protocol and data"
        if self.ids is None:
            n, m = len(self.vectors), len(scan_ids)
            if n < m:
                raise DataError(f"descriptors {self.path} hold {n} rows for the {m} scans this run "
                                f"evaluates: scan {scan_ids[n]} (id {n} of the list) has none; write {want}")
            if n > m:
                raise DataError(f"descriptors {self.path} hold {n} rows for the {m} scans this run "
                                f"evaluates: row {m} and after are extra; write {want}")
            return self.vectors
        index = {sid: i for i, sid in enumerate(self.ids)}
        missing = [sid for sid in scan_ids if sid not in index]
        if missing:
            raise DataError(f"descriptors {self.path} have none for scan {missing[0]} ({len(missing)} "
                            f"of the {len(scan_ids)} scans this run evaluates are missing); write {want}")
        wanted = set(scan_ids)
        extra = [sid for sid in self.ids if sid not in wanted]
        if extra:
            raise DataError(f"descriptors {self.path} hold scan {extra[0]}, which this run does not "
                            f"evaluate ({len(extra)} such scans): write {want}")
        return self.vectors[[index[sid] for sid in scan_ids]]


def read_descriptor_file(path: Path | str) -> DescriptorFile:
    path = Path(path)
    check_descriptor_path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"descriptors {path} cannot be read ({exc.strerror}): check its "
                        "permissions") from None
    sha = hashlib.sha256(data).hexdigest()
    suffix = path.suffix.lower()
    if suffix == ".npy":
        layout, ids, vectors = "array", None, _numeric(_load_npy(path, data), path, "the array")
        if vectors.ndim != 2:
            raise DataError(f"descriptors {path} hold an array of shape {vectors.shape}, not (scans, "
                            f"dims): save one row per scan ({_FIX})")
    else:
        members = _load_npz(path, data) if suffix == ".npz" else _load_h5(path, data)
        layout, ids, vectors = _keyed(path, members)
    vectors = _unit_scale(vectors)
    if vectors.shape[1] == 0 or len(vectors) == 0:
        raise DataError(f"descriptors {path} are empty (shape {vectors.shape}): {_FIX}")
    bad = np.flatnonzero(~np.isfinite(vectors).all(axis=1))
    if len(bad):
        who = f"scan {ids[bad[0]]}" if ids is not None else f"row {bad[0]}"
        raise DataError(f"descriptors {path}: the descriptor of {who} holds NaN or infinite values "
                        f"({len(bad)} such descriptors): give finite ones")
    return DescriptorFile(path, sha, layout, ids, vectors)


# Within this range of the largest magnitude, float32 distances of descriptors up to 2**40
# long neither overflow nor vanish, and the descriptors are kept in their own units (so are the
# record's loop-closure distance thresholds).
_SAFE_EXPONENTS = (-40, 40)


def _unit_scale(vectors: np.ndarray) -> np.ndarray:
    """The descriptors as float32; where their largest finite magnitude lies outside the safe
    range, all scaled by the one power of two that brings it into [0.5, 1): no distance of
    float32 rows then overflows or vanishes, and since the scaling is exact, it changes no
    ranking by either similarity."""
    wide = np.asarray(vectors, dtype=np.float64)
    finite = np.abs(wide[np.isfinite(wide)])
    largest = float(finite.max()) if finite.size else 0.0
    exponent = int(np.frexp(largest)[1]) if largest > 0 else 0
    if largest > 0 and not _SAFE_EXPONENTS[0] <= exponent <= _SAFE_EXPONENTS[1]:
        wide = np.ldexp(wide, -exponent)
    return wide.astype(np.float32)


def check_descriptor_path(path: Path) -> None:
    """Refuse, before any work, a path that is not a readable descriptor file."""
    if path.suffix.lower() not in SUFFIXES:
        raise DataError(f"descriptors {path}: use a {', '.join(SUFFIXES)} file ({_FIX})")
    if not path.exists():
        raise DataError(f"descriptors {path} do not exist: check the path")
    if not path.is_file():
        raise DataError(f"descriptors {path} is not a file: pass the descriptor file itself")
    try:
        with open(path, "rb"):
            pass
    except OSError as exc:
        raise DataError(f"descriptors {path} cannot be read ({exc.strerror}): check its "
                        "permissions") from None


def _load_npy(path: Path, data: bytes) -> np.ndarray:
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DataError(f"descriptors {path} are not a readable .npy array ({exc}): save them "
                        "with numpy.save") from None


def _load_npz(path: Path, data: bytes) -> dict[str, np.ndarray]:
    fix = "save them with numpy.savez, ids as a str array"
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            members = {name: npz[name] for name in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise DataError(f"descriptors {path} are not a readable .npz archive of plain arrays "
                        f"({exc}): {fix}") from None
    for name, member in members.items():
        if not isinstance(member, np.ndarray):
            raise DataError(f"descriptors {path}: member {name!r} of the archive is not a numpy "
                            f"array: {fix}, and nothing else in the archive")
    return members


def _load_h5(path: Path, data: bytes) -> dict[str, np.ndarray]:
    import h5py

    try:
        with h5py.File(io.BytesIO(data), "r") as f:
            members = {}
            for name, item in f.items():
                if not isinstance(item, h5py.Dataset):
                    raise DataError(f"descriptors {path}: {name!r} is a group; keep the datasets "
                                    f"at the file's root ({_FIX})")
                try:
                    value = item.asstr()[()] if h5py.check_string_dtype(item.dtype) else item[()]
                except UnicodeDecodeError:
                    raise DataError(_not_utf8(path, name)) from None
                members[name] = np.asarray(value)
            return members
    except OSError as exc:
        raise DataError(f"descriptors {path} are not a readable HDF5 file ({exc})") from None


def _not_utf8(path: Path, name: str) -> str:
    return (f"descriptors {path}: {name!r} holds text that is not valid UTF-8: write the scan ids "
            "as UTF-8 strings, as `vinebench export --format ids` lists them")


def _keyed(path: Path, members: dict[str, np.ndarray]) -> tuple[str, list[str], np.ndarray]:
    """(layout, ids, vectors) of an archive in one of the two keyed layouts."""
    if not members:
        raise DataError(f"descriptors {path} hold no arrays: {_FIX}")
    if "descriptors" in members or "ids" in members:
        if set(members) - {"ids", "descriptors"} or len(members) != 2:
            raise DataError(f"descriptors {path} must hold the arrays 'ids' and 'descriptors' and "
                            f"nothing else; they hold {', '.join(sorted(members))}")
        ids = _ids(path, members["ids"])
        vectors = _numeric(members["descriptors"], path, "'descriptors'")
        if vectors.ndim != 2 or len(vectors) != len(ids):
            raise DataError(f"descriptors {path}: 'descriptors' has shape {vectors.shape}, but "
                            f"{len(ids)} ids need ({len(ids)}, dims)")
        layout = "ids+descriptors"
    else:
        ids = list(members)
        dim = None
        rows = []
        for sid in ids:
            vec = _numeric(members[sid], path, f"scan {sid}")
            if vec.ndim != 1:
                raise DataError(f"descriptors {path}: scan {sid} has a descriptor of shape "
                                f"{vec.shape}, not (dims,): save one 1-D array per scan")
            if dim is not None and len(vec) != dim:
                raise DataError(f"descriptors {path}: scan {sid} has a descriptor of {len(vec)} "
                                f"dimensions, the scans before it {dim}: give every scan a "
                                "descriptor of the same length")
            dim = len(vec)
            rows.append(vec)
        vectors = np.stack(rows)
        layout = "per-scan"
    seen: set[str] = set()
    for sid in ids:
        if sid in seen:
            raise DataError(f"descriptors {path} hold scan {sid} twice: give each scan one descriptor")
        seen.add(sid)
    return layout, ids, vectors


def _ids(path: Path, ids: np.ndarray) -> list[str]:
    if ids.ndim != 1:
        raise DataError(f"descriptors {path}: 'ids' has shape {ids.shape}, not (scans,)")
    if ids.dtype.kind == "S":
        try:
            ids = np.char.decode(ids, "utf-8")
        except UnicodeDecodeError:
            raise DataError(_not_utf8(path, "ids")) from None
    if ids.dtype.kind not in "UO" or not all(isinstance(s, str) for s in ids.tolist()):
        raise DataError(f"descriptors {path}: 'ids' holds {ids.dtype} values, not scan id strings")
    return [str(s) for s in ids.tolist()]


def _numeric(array: np.ndarray, path: Path, what: str) -> np.ndarray:
    if array.dtype.kind not in "iuf":
        raise DataError(f"descriptors {path}: {what} holds {array.dtype} values, not numbers")
    return array


def file_sha256(path: Path) -> str:
    """The SHA-256 of a descriptor file, checked to be one first."""
    from vinebench.hashing import file_hash

    check_descriptor_path(path)
    try:
        return file_hash(path, 64)
    except OSError as exc:
        raise DataError(f"descriptors {path} cannot be read ({exc.strerror}): check its "
                        "permissions") from None
