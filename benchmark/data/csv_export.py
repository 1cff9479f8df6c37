"""The CSV export layout the seed code reads (docs/reference.md section 6).

TEMPO-VINE::

    vmd/{vineyard|pergola}/<run>/gps.csv                      timestamp, latitude, longitude, altitude
    vmd/{vineyard|pergola}/<run>/pointcloud/lidar3d_0/<ts>.csv  Velodyne scans: x, y, z, intensity
    vmd/{vineyard|pergola}/<run>/pointcloud/lidar3d_1/<ts>.csv  Livox scans

BLT::

    blt/ktima/<YYYY-MM-DD-hh-mm-ss>/robot0/gps0/data.csv        #timestamp [ns], latitude, longitude,
                                                               altitude, ...
    blt/ktima/<YYYY-MM-DD-hh-mm-ss>/robot0/lidar_3d/data/<ns>.csv

Column names are matched as written, ignoring case, a leading '#', spaces and a bracketed unit
('#timestamp [ns]' is the timestamp in nanoseconds). Times without a unit are told apart by size
(seconds, milliseconds, microseconds or nanoseconds since 1970). The exports carry no fix status:
a fix that is not dropped is recorded with status 0 (a fix of unknown quality) unless a status column
is present.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from vinebench.data.pointcloud2 import INTENSITY_FIELDS
from vinebench.data.sources import Probe, Survey
from vinebench.errors import DataError

TEMPO_LIDAR_FOLDERS = {"velodyne": "lidar3d_0", "livox": "lidar3d_1"}
_UNITS = {"ns": 1, "us": 1_000, "µs": 1_000, "ms": 1_000_000, "s": 1_000_000_000}


def _column(name: str) -> tuple[str, str | None]:
    text = str(name).strip().lstrip("#").strip().lower()
    unit = None
    m = re.search(r"\[([^\]]*)\]|\(([^)]*)\)", text)
    if m:
        unit = (m.group(1) or m.group(2) or "").strip()
        text = (text[:m.start()] + text[m.end():]).strip()
    return re.sub(r"[\s-]+", "_", text), unit


def _scale_for(values: np.ndarray) -> int:
    """Nanoseconds per unit of unit-less times since 1970, told by their size."""
    v = float(np.nanmedian(np.abs(values))) if len(values) else 0.0
    if v > 1e17:
        return 1
    if v > 1e14:
        return 1_000
    if v > 1e11:
        return 1_000_000
    return 1_000_000_000


def to_ns(values, unit: str | None = None) -> np.ndarray:
    """Times (any numeric type, or strings of digits) as int64 nanoseconds."""
    arr = np.asarray(values)
    if unit is not None:
        scale = _UNITS.get(unit.lower())
        if scale is None:
            raise DataError(f"time unit {unit!r} is not one of {', '.join(_UNITS)}")
    else:
        scale = _scale_for(arr.astype(np.float64))
    if arr.dtype.kind in "iu":
        return arr.astype(np.int64) * scale
    return np.round(arr.astype(np.float64) * scale).astype(np.int64)


def _read_table(path: Path, what: str):
    import pandas as pd

    try:
        return pd.read_csv(path, skipinitialspace=True)
    except (OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise DataError(f"{path}: cannot read the {what} ({exc}): the file is damaged") from None
    except pd.errors.EmptyDataError:
        return pd.DataFrame()


def read_fixes(path: Path) -> dict:
    """The fixes of a gps.csv / data.csv as Survey fix columns (no receive times)."""
    if not path.is_file():
        raise DataError(f"{path} is missing: a CSV export needs its GNSS file there")
    table = _read_table(path, "GNSS file")
    cols = {}
    for c in table.columns:
        name, unit = _column(c)
        cols.setdefault(name, (c, unit))

    def find(*names: str):
        return next((cols[n] for n in names if n in cols), None)

    t = find("timestamp", "time", "stamp", "t", "time_stamp")
    lat = find("latitude", "lat")
    lon = find("longitude", "lon", "lng", "long")
    if t is None or lat is None or lon is None:
        raise DataError(f"{path}: expected columns timestamp, latitude, longitude (found: "
                        f"{', '.join(map(str, table.columns)) or 'none'}): not a GNSS export")
    alt = find("altitude", "alt", "height")
    status = find("status", "fix_status", "navsat_status")
    try:
        t_ns = to_ns(table[t[0]].to_numpy(), t[1])
        out = {
            "header_ns": t_ns,
            "log_ns": None,
            "lat": table[lat[0]].to_numpy(dtype=np.float64),
            "lon": table[lon[0]].to_numpy(dtype=np.float64),
            "alt": (table[alt[0]].to_numpy(dtype=np.float64) if alt else np.zeros(len(table))),
            "status": (table[status[0]].to_numpy(dtype=np.int64) if status
                       else np.zeros(len(table), dtype=np.int64)),
        }
    except (ValueError, TypeError) as exc:
        raise DataError(f"{path}: a GNSS column is not numeric ({exc})") from None
    return out


def read_cloud(path: Path) -> np.ndarray:
    """(N, 4) float32 x, y, z, intensity of one scan file (intensity 0 when absent)."""
    table = _read_table(path, "scan")
    if table.empty and len(table.columns) == 0:
        return np.zeros((0, 4), dtype=np.float32)
    names = {_column(c)[0]: c for c in table.columns}
    if not {"x", "y", "z"} <= set(names):
        numeric = all(re.fullmatch(r"[-+0-9.eE]+", str(c).strip()) for c in table.columns)
        if not numeric or len(table.columns) < 3:
            raise DataError(f"{path}: expected columns x, y, z[, intensity] (found: "
                            f"{', '.join(map(str, table.columns))}): not a scan export")
        import pandas as pd

        table = pd.read_csv(path, header=None, skipinitialspace=True)
        names = {k: table.columns[i] for i, k in enumerate(["x", "y", "z", "intensity"])
                 if i < len(table.columns)}
    inten = next((names[n] for n in INTENSITY_FIELDS if n in names), None)
    out = np.zeros((len(table), 4), dtype=np.float32)
    try:
        for j, c in enumerate("xyz"):
            out[:, j] = table[names[c]].to_numpy(dtype=np.float32)
        if inten is not None:
            out[:, 3] = table[inten].to_numpy(dtype=np.float32)
    except (ValueError, TypeError) as exc:
        raise DataError(f"{path}: a coordinate column is not numeric ({exc})") from None
    return out


def _scan_files(folder: Path) -> tuple[list[Path], np.ndarray, str | None]:
    """Scan files of a folder sorted by the time in their names, and those times in ns."""
    if not folder.is_dir():
        raise DataError(f"{folder} is missing: the export has no scans for this sensor")
    files = [f for f in folder.iterdir() if f.suffix == ".csv" and not f.name.startswith(".")]
    stems = []
    for f in files:
        try:
            stems.append(int(f.stem) if f.stem.isdigit() else float(f.stem))
        except ValueError:
            raise DataError(f"{f}: scan files are named by their timestamp (<time>.csv)") from None
    if not files:
        return [], np.zeros(0, dtype=np.int64), None
    kinds = {type(s) for s in stems}
    if kinds == {int}:
        ns = to_ns(np.asarray(stems, dtype=np.int64))
    else:
        ns = to_ns(np.asarray(stems, dtype=np.float64))
    order = np.argsort(ns, kind="stable")
    return [files[i] for i in order], ns[order], None


class _CsvSource:
    storage = "CSV export"

    def __init__(self, target: Path):
        self.target = Path(target)
        self.name = str(self.target)
        self._files: list[Path] = []
        self._scan_ns = np.zeros(0, dtype=np.int64)
        self._fixes: dict | None = None
        self.probe_result: Probe | None = None

    def _lidar_folder(self, sensor: str) -> Path:
        raise NotImplementedError

    def _gps_file(self) -> Path:
        raise NotImplementedError

    def probe(self, sensor: str, lidar_topic: str | None, gnss_topic: str | None) -> Probe:
        folder = self._lidar_folder(sensor)
        self._files, self._scan_ns, _ = _scan_files(folder)
        self._fixes = read_fixes(self._gps_file())
        start = int(self._scan_ns[0]) if len(self._scan_ns) else None
        self.probe_result = Probe(str(folder.relative_to(self.target)), "CSV", len(self._files),
                                  str(self._gps_file().relative_to(self.target)),
                                  len(self._fixes["lat"]), start)
        return self.probe_result

    def first_fix(self) -> tuple[float, float] | None:
        f = self._fixes
        ok = (f["status"] >= 0) & np.isfinite(f["lat"]) & np.isfinite(f["lon"]) & (
            (f["lat"] != 0) | (f["lon"] != 0))
        i = np.flatnonzero(ok)
        return (float(f["lat"][i[0]]), float(f["lon"][i[0]])) if len(i) else None

    def survey(self, advance: Callable[[int], None]) -> Survey:
        advance(len(self._files) + len(self._fixes["lat"]))
        return Survey(self._scan_ns.copy(), None, self._fixes)

    def clouds(self, ordinals: np.ndarray, advance) -> Iterator[tuple[int, np.ndarray]]:
        for k in ordinals:
            advance(1)
            yield int(k), read_cloud(self._files[int(k)])


class TempoCsvRun(_CsvSource):
    """vmd/{vineyard|pergola}/<run>/ of the TEMPO-VINE export."""

    def _lidar_folder(self, sensor: str) -> Path:
        sub = TEMPO_LIDAR_FOLDERS.get(sensor)
        if sub is None:
            raise DataError(f"{self.target}: the TEMPO-VINE export has Velodyne (lidar3d_0) and "
                            f"Livox (lidar3d_1) scans, not {sensor}: check --sensor")
        return self.target / "pointcloud" / sub

    def _gps_file(self) -> Path:
        return self.target / "gps.csv"


class BltCsvRecording(_CsvSource):
    """blt/<site>/<YYYY-MM-DD-hh-mm-ss>/ of the BLT export."""

    def _lidar_folder(self, sensor: str) -> Path:
        if sensor != "ouster":
            raise DataError(f"{self.target}: the BLT export has Ouster scans "
                            f"(robot0/lidar_3d), not {sensor}: check --sensor")
        return self.target / "robot0" / "lidar_3d" / "data"

    def _gps_file(self) -> Path:
        return self.target / "robot0" / "gps0" / "data.csv"
