"""Small bags with known trajectories and known clouds, written with rosbags' writers.

A robot drives north at `speed` m/s from a known UTM point; fixes (NavSatFix, from the inverse UTM
conversion) come at `fix_hz` from t0, scans at `scan_hz` from 0.37 periods after t0 (so no scan is
equally near two fixes and no two fixes are exactly one step apart). Point j of
scan k is (k + 1, 0.5 j, 0.25) with intensity j % 7, plus zero and NaN returns that ingest must
remove. Messages are serialized by rosbags (Livox CustomMsg through rosbags' message objects too,
unless fast=True), so decoding is checked against an independent serializer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vinebench.data import livox
from vinebench.data.bagwriter import (LIVOX_PC2_DTYPE, OUSTER_DTYPE, TOPICS, VELODYNE_DTYPE,
                                      BagWriter)
from vinebench.data.gnss import utm_to_latlon

T0 = 1_655_200_000 * 10**9  # 2022-06-14 09:46:40 UTC
ORIGINS = {"aglie": (405150.0, 5025000.0, 32), "ktima": (663150.0, 4479480.0, 34),
           "riseholme": (665378.9, 5905175.8, 30)}
LATENCY_NS = 3_000_000  # receive time = header stamp + 3 ms


@dataclass
class Written:
    """What a fixture bag holds, for the tests to check against."""

    path: Path
    scan_t: np.ndarray            # header stamps, seconds
    fix_t: np.ndarray             # header stamps of the fixes written, seconds
    origin: tuple[float, float, int]
    speed: float
    t0: float
    clouds: dict[int, np.ndarray] = field(default_factory=dict)  # scan index -> after cleaning

    def northing_at(self, t: np.ndarray) -> np.ndarray:
        return self.origin[1] + self.speed * (np.asarray(t) - self.t0)


def scan_points(k: int, n: int = 12) -> np.ndarray:
    """(n, 4) float32: the real returns of scan k."""
    j = np.arange(n)
    return np.c_[np.full(n, k + 1.0), 0.5 * j, np.full(n, 0.25), j % 7].astype(np.float32)


def _with_bad_returns(good: np.ndarray, nan: bool) -> np.ndarray:
    """Good points with two zero returns and (if nan) two NaN returns interleaved."""
    bad = np.zeros((4 if nan else 2, 4), np.float32)
    if nan:
        bad[2:, :3] = np.nan
    out = np.concatenate([bad[:1], good[:5], bad[1:], good[5:]])
    return out


def structured(points: np.ndarray, dtype: np.dtype) -> np.ndarray:
    arr = np.zeros(len(points), dtype=dtype)
    arr["x"], arr["y"], arr["z"] = points[:, 0], points[:, 1], points[:, 2]
    arr["intensity"] = points[:, 3]
    return arr


def write_recording(path: Path, container: str, sensor: str, *, seconds: float = 10.0,
                    scan_hz: float = 10.0, fix_hz: float = 5.0, speed: float = 1.1,
                    site: str = "aglie", status=2, skip_fix=None, n_points: int = 12,
                    lidar_topic: str | None = None, gnss_topic: str | None = None,
                    message: str | None = None, fast: bool = False, t0_ns: int = T0,
                    scan_stamps=None, extra=None, with_gnss: bool = True,
                    empty_clouds: bool = False, window=None, gnss_offset_s: float = 0.0
                    ) -> Written:
    """Write one recording. `message` picks the lidar message ("custom", "pc2"); default: Livox
    CustomMsg for livox, PointCloud2 otherwise. `status` is a number or a function of the fix
    index; `skip_fix(i, t)` leaves fixes out; `scan_stamps` overrides the scan header stamps (ns)
    (receive times stay nominal); `window=(a, b)` writes only what falls in [a, b) seconds after
    t0; `gnss_offset_s` shifts the GNSS clock; `extra(writer)` writes more topics."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    e0, n0, zone = ORIGINS[site]
    message = message or ("custom" if sensor == "livox" else "pc2")
    lidar_topic = lidar_topic or TOPICS[sensor]
    gnss_topic = gnss_topic or TOPICS["gnss-blt" if site != "aglie" else "gnss-tempo-vine"]
    n_fix = int(round(seconds * fix_hz)) + 1
    fix_t = t0_ns + np.round(np.arange(n_fix) / fix_hz * 1e9).astype(np.int64)
    n_scan = int(round(seconds * scan_hz))
    scan_t = t0_ns + np.round((np.arange(n_scan) + 0.37) / scan_hz * 1e9).astype(np.int64)
    stamps = scan_t if scan_stamps is None else np.asarray(scan_stamps, dtype=np.int64)
    shift = int(round(gnss_offset_s * 1e9))
    written_fix = []
    expected: dict[int, np.ndarray] = {}
    with BagWriter(path, container) as w:
        events = [(int(t), 0, i) for i, t in enumerate(fix_t)] if with_gnss else []
        events += [(int(t), 1, k) for k, t in enumerate(scan_t)]
        for t, kind, i in sorted(events):
            if window is not None and not window[0] <= (t - t0_ns) / 1e9 < window[1]:
                continue
            if kind == 0:
                tt = (t - t0_ns) / 1e9
                if skip_fix is not None and skip_fix(i, tt):
                    continue
                lat, lon = utm_to_latlon(e0, n0 + speed * tt, zone)
                st = status(i) if callable(status) else status
                w.write_navsatfix(gnss_topic, t + LATENCY_NS + shift, float(lat), float(lon),
                                  250.0, st, stamp_ns=t + shift)
                written_fix.append(t)
                continue
            good = scan_points(i, n_points)
            if empty_clouds:
                good = good[:0]
            if message == "custom":
                raw = _with_bad_returns(good, nan=False)
                pts = livox.points_array(raw[:, 0], raw[:, 1], raw[:, 2], raw[:, 3],
                                         np.arange(len(raw)), 0, np.arange(len(raw)) % 4)
                w.write_livox(lidar_topic, t + LATENCY_NS, pts, stamp_ns=stamps[i], fast=fast)
            else:
                raw = _with_bad_returns(good, nan=True)
                if sensor == "ouster":
                    arr = structured(raw, OUSTER_DTYPE)
                    arr["ring"] = np.arange(len(raw)) % 4
                    arr["range"] = 1000
                    if len(arr) % 4 == 0:
                        arr = arr.reshape(4, -1)  # organised, 4 rings
                elif sensor == "velodyne":
                    arr = structured(raw, VELODYNE_DTYPE)
                    arr["ring"] = np.arange(len(raw)) % 16
                    arr["time"] = np.linspace(0, 0.1, len(raw))
                else:
                    arr = structured(raw, LIVOX_PC2_DTYPE)
                    arr["timestamp"] = t / 1e9
                w.write_pointcloud2(lidar_topic, t + LATENCY_NS, arr, stamp_ns=stamps[i])
            expected[i] = good
        if extra is not None:
            extra(w)
    return Written(path, scan_t / 1e9, np.asarray(written_fix) / 1e9, (e0, n0, zone), speed,
                   t0_ns / 1e9, expected)


def expected_samples(fix_t: np.ndarray, scan_t: np.ndarray, northing, step: float,
                     max_gap: float = 2.0) -> np.ndarray:
    """Indices of the scans the rule of docs/reference.md section 5 keeps (written out plainly, independent of
    vinebench.data.sampling): keep a fix farther than `step` from the last kept one, take the scan
    nearest in time; scans outside the fixes or between fixes more than max_gap apart are not
    candidates. `fix_t` are the usable fixes."""
    fix_t = sorted(fix_t)
    ns = [northing(t) for t in fix_t]

    def placed(t: float) -> bool:
        if not fix_t[0] <= t <= fix_t[-1]:
            return False
        before = max(f for f in fix_t if f <= t)
        after = min(f for f in fix_t if f >= t)
        return after - before <= max_gap

    inside = [k for k, t in enumerate(scan_t) if placed(t)]
    kept_fix = [0]
    for i in range(1, len(fix_t)):
        if abs(ns[i] - ns[kept_fix[-1]]) > step:
            kept_fix.append(i)
    out = []
    for i in kept_fix:
        best = min(inside, key=lambda k: (abs(scan_t[k] - fix_t[i]), k))
        if abs(scan_t[best] - fix_t[i]) <= max_gap and best not in out:
            out.append(best)
    return np.array(sorted(out))


def write_csv_export(folder: Path, layout: str, *, seconds: float = 10.0, speed: float = 1.1,
                     t0_ns: int = T0, sensor: str = "livox", status_column: bool = False) -> Written:
    """The seed code's CSV export of one run: layout "tempo" (folder = vmd/<section>/<run>, times
    in seconds, as written by the TEMPO-VINE export) or "blt" (folder = blt/<site>/<date-time>,
    '#timestamp [ns]' and <ns>.csv names). The same trajectory and clouds as write_recording."""
    folder = Path(folder)
    site = "aglie" if layout == "tempo" else "ktima"
    e0, n0, zone = ORIGINS[site]
    fix_t = t0_ns + np.round(np.arange(int(seconds * 5) + 1) / 5 * 1e9).astype(np.int64)
    scan_t = t0_ns + np.round((np.arange(int(seconds * 10)) + 0.37) / 10 * 1e9).astype(np.int64)
    lat, lon = utm_to_latlon(np.full(len(fix_t), e0), n0 + speed * (fix_t - t0_ns) / 1e9, zone)
    if layout == "tempo":
        gps = folder / "gps.csv"
        lidar = folder / "pointcloud" / ("lidar3d_1" if sensor == "livox" else "lidar3d_0")
        head = "timestamp,latitude,longitude,altitude"
        rows = [f"{t / 1e9:.9f},{a:.12f},{o:.12f},250.0" for t, a, o in zip(fix_t, lat, lon)]
        names = [f"{t / 1e9:.6f}" for t in scan_t]
    else:
        gps = folder / "robot0" / "gps0" / "data.csv"
        lidar = folder / "robot0" / "lidar_3d" / "data"
        head = "#timestamp [ns],latitude,longitude,altitude" + (",status" if status_column else "")
        rows = [f"{t},{a:.12f},{o:.12f},250.0" + (f",{-1 if i == 3 else 2}" if status_column else "")
                for i, (t, a, o) in enumerate(zip(fix_t, lat, lon))]
        names = [str(t) for t in scan_t]
    gps.parent.mkdir(parents=True, exist_ok=True)
    lidar.mkdir(parents=True, exist_ok=True)
    gps.write_text(head + "\n" + "\n".join(rows) + "\n")
    expected = {}
    for k, name in enumerate(names):
        good = scan_points(k)
        raw = _with_bad_returns(good, nan=True)
        lines = ["x, y, z, intensity"] + [", ".join("nan" if np.isnan(v) else f"{v:g}" for v in p)
                                          for p in raw]
        (lidar / f"{name}.csv").write_text("\n".join(lines) + "\n")
        expected[k] = good
    written_fix = fix_t if not status_column else np.delete(fix_t, 3)
    return Written(folder, scan_t / 1e9, written_fix / 1e9, (e0, n0, zone), speed, t0_ns / 1e9,
                   expected)


def assert_stored(store, row: int, cloud: np.ndarray) -> None:
    """Scan `row` of a (schema-2) store reads back as `cloud`: coordinates within half the file's
    coordinate step (plus float32 rounding), and the drivers' integer intensities exactly."""
    back = store.cloud(row)
    step_m = int(store.table["step_mm"].iloc[row]) / 1000
    assert back.shape == cloud.shape and back.dtype == np.float32
    err = np.abs(back[:, :3].astype(np.float64) - cloud[:, :3])
    assert (err <= step_m / 2 + np.spacing(np.abs(back[:, :3])) / 2 + 1e-12).all()
    assert np.array_equal(back[:, 3], cloud[:, 3])
