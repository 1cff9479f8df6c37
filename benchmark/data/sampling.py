"""Which scans of a run to keep: time base, positions at scan times, distance-based sampling.

The rule of the seed code (docs/reference.md section 5): walk the GNSS fixes in time order and keep a fix
when it is farther than the step from the last kept one (the first fix is kept); for each kept fix
take the scan nearest in time. The kept scan's position is the track interpolated at its own time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.data.gnss import Drops, Track, build_track, interpolate, monotonic_keep
from vinebench.errors import DataError

DEFAULT_MAX_GAP = 2.0  # seconds between two fixes beyond which scans in between get no position


def distance_sample(easting: np.ndarray, northing: np.ndarray, step: float) -> np.ndarray:
    """Indices of the fixes kept: the first, then each one farther than `step` from the last kept."""
    if len(easting) == 0:
        return np.zeros(0, dtype=np.int64)
    e = np.asarray(easting, dtype=np.float64).tolist()
    n = np.asarray(northing, dtype=np.float64).tolist()
    step2 = float(step) ** 2
    kept = [0]
    le, ln = e[0], n[0]
    for i in range(1, len(e)):
        de, dn = e[i] - le, n[i] - ln
        if de * de + dn * dn > step2:
            kept.append(i)
            le, ln = e[i], n[i]
    return np.asarray(kept, dtype=np.int64)


def nearest(t_sorted: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Index into `t_sorted` (increasing) of the time nearest each target (earlier on ties)."""
    i = np.searchsorted(t_sorted, targets)
    hi = np.clip(i, 0, len(t_sorted) - 1)
    lo = np.clip(i - 1, 0, len(t_sorted) - 1)
    return np.where(np.abs(t_sorted[hi] - targets) < np.abs(targets - t_sorted[lo]), hi, lo)


def overlap(a: np.ndarray, b: np.ndarray) -> bool:
    return len(a) > 0 and len(b) > 0 and max(a.min(), b.min()) <= min(a.max(), b.max())


def choose_time_base(scan_header, scan_log, fix_header, fix_log, where: str
                     ) -> tuple[np.ndarray, np.ndarray, str]:
    """Scan and fix times (int64 ns) on one clock: header stamps when both streams have them and
    they overlap, else receive (bag) times."""
    sh = np.asarray(scan_header, dtype=np.int64)
    fh = np.asarray(fix_header, dtype=np.int64)
    why = None
    if (sh <= 0).any() or (fh <= 0).any():
        why = "header stamps are missing"
    elif not overlap(sh, fh):
        why = "header stamps of scans and fixes do not overlap"
    if why is None:
        return sh, fh, "header stamps" if scan_log is not None else "timestamps"
    if scan_log is None or fix_log is None:
        if why.startswith("header stamps of"):
            raise DataError(f"{where}: scan times ({_span(sh)}) and fix times ({_span(fh)}) do "
                            "not overlap: the scans and the GNSS file are not of the same run")
        return sh, fh, "timestamps"
    sl = np.asarray(scan_log, dtype=np.int64)
    fl = np.asarray(fix_log, dtype=np.int64)
    if not overlap(sl, fl):
        raise DataError(f"{where}: lidar scans ({_span(sl)}) and GNSS fixes ({_span(fl)}) do not "
                        "overlap in time, neither by header stamps nor by receive times")
    return sl, fl, f"receive times ({why})"


def _span(ns: np.ndarray) -> str:
    if len(ns) == 0:
        return "none"
    return f"{ns.min() / 1e9:.3f} .. {ns.max() / 1e9:.3f} s"


@dataclass(frozen=True)
class Plan:
    """The scans of one run to keep, by ordinal in the lidar topic, with their GNSS positions."""

    ordinals: np.ndarray
    t_ns: np.ndarray
    easting: np.ndarray
    northing: np.ndarray
    status: np.ndarray
    track: Track
    time_base: str
    drops: Drops


def plan_run(scan_header, scan_log, fixes: dict, zone: int, step: float, max_gap: float,
             where: str, lidar_topic: str = "lidar", gnss_topic: str = "GNSS") -> Plan:
    """Time base, usable fixes, scan positions and sampling of one run (no cloud is read)."""
    drops = Drops()
    n_scans = len(scan_header)
    if n_scans == 0:
        raise DataError(f"{where}: the lidar topic {lidar_topic} has no messages")
    if len(fixes["lat"]) == 0:
        raise DataError(f"{where}: the GNSS topic {gnss_topic} has no messages: no fix at all, so "
                        "no scan can be placed")
    ts_ns, tf_ns, base = choose_time_base(scan_header, scan_log, fixes["header_ns"],
                                          fixes.get("log_ns"), where)
    ts, tf = ts_ns / 1e9, tf_ns / 1e9
    track = build_track(tf, fixes["lat"], fixes["lon"], fixes["status"], zone, drops, where)
    if len(track) == 0:
        why = "; ".join(f"{r}: {c}" for (w, r), c in drops.counts.items() if w == "fix")
        raise DataError(f"{where}: no usable GNSS fix on {gnss_topic}: all {len(fixes['lat'])} "
                        f"fixes were dropped ({why}); no scan can be placed")
    keep, dup, back = monotonic_keep(ts_ns)
    if back > n_scans // 2:
        raise DataError(f"{where}: {back} of the {n_scans} scans on {lidar_topic} are stamped "
                        "earlier than a scan before them: the clock jumped back during the "
                        "recording; split the bag at the jump and ingest the parts as runs")
    drops.add("scan", "duplicate timestamp", dup)
    drops.add("scan", "timestamp out of order", back)
    ordinals = np.flatnonzero(keep)
    pos = interpolate(track, ts[ordinals], max_gap, drops)
    ordinals = ordinals[pos.valid]
    t_valid = ts[ordinals]
    e, n, st = pos.easting[pos.valid], pos.northing[pos.valid], pos.status[pos.valid]
    if len(ordinals) == 0:
        why = "; ".join(f"{r}: {c}" for (w, r), c in drops.counts.items() if w == "scan")
        raise DataError(f"{where}: none of its {n_scans} scans has a GNSS position ({why})")
    sampled = distance_sample(track.easting, track.northing, step)
    pick = nearest(t_valid, track.t[sampled])
    close = np.abs(t_valid[pick] - track.t[sampled]) <= max_gap
    drops.add("sample", f"no scan within {max_gap:g} s", int((~close).sum()))
    pick = pick[close]
    unique = np.unique(pick)
    drops.add("sample", "its nearest scan was taken already", len(pick) - len(unique))
    drops.add("scan", f"between samples (one every {step:g} m)", len(t_valid) - len(unique))
    chosen = ordinals[unique]
    return Plan(chosen, ts_ns[chosen], e[unique], n[unique], st[unique], track, base, drops)
