"""Passes, headland turns and inter-row ids of every scan, from the trajectory alone.

Nothing here reads a twin's layout, so the labels exist for a real store as for a synthetic one
(vinebench.synth.rowcheck holds them against a twin's own rows). Per (site, section):

1. the row axis: the length-weighted axial mean of the direction of travel between consecutive
   scans of every run, refined on the links within ROW_AXIS_TOLERANCE_DEG of the first estimate;
2. each scan's `along` and `lateral` coordinates on that axis and across it;
3. passes: in each run (time order) a link between consecutive scans drives along the rows when
   the heading over a window around it (the chord of the scans around the link that first spans
   HEADING_WINDOW_M, so that GNSS noise on short links does not break a pass) lies within
   ROW_AXIS_TOLERANCE_DEG of the axis (either way), and the link moves less than LATERAL_JUMP_M
   across it; a maximal chain of such links spanning at least MIN_PASS_M along the axis is a pass
   (so a turn breaks a pass however sparsely the run is sampled);
4. inter-rows: the passes' median lateral offsets, sorted, split wherever two neighbours lie more
   than ROW_GAP_M apart: one inter-row per group, numbered across the site's sections in order;
5. row ends: where a pass ends in a turn (the run goes on), the turn began at the point that the
   time between the pass end and the run's next (or previous) scan, at the pass's own speed,
   allows for driving on along the rows to it, across them and back (`_turn_point`); a robot
   drives clear of the end posts before it turns, so per inter-row and end the rows end
   ROW_END_MARGIN_M inside the median of those points of it and its neighbouring inter-rows (an
   inter-row with no turn at an end borrows the nearest inter-row's end). Pass scans beyond the
   row ends are headland; a scan outside every pass that lies on an inter-row's line (within
   LATERAL_JUMP_M) and within its rows is in it.

Every scan is then `in_row` (with its pass and inter-row), `headland`, or `unknown`: the scans of
a run in which no pass is found (a few scans, a stationary run) get no made-up label. Each sensor's
scans are labelled from that sensor's runs alone, so a scan's labels are the same whether or not
the store also holds another sensor's scans (inter-row ids are numbered per sensor, then offset
past the ids of the sensors before it). Labels are cached under the cache folder, keyed by the
store's fingerprint and LABEL_VERSION (vinebench.data.rows_cache).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from vinebench.data.store import RUN_KEY_COLUMNS as RUN_COLUMNS

ROW_AXIS_TOLERANCE_DEG = 15.0
LATERAL_JUMP_M = 0.75
HEADING_WINDOW_M = 5.0
MIN_PASS_M = 10.0
ROW_GAP_M = 1.0
ROW_END_MARGIN_M = 3.0
LABEL_VERSION = 2   # bump when a change alters the labels (it keys their cache)
PLACES = ("in_row", "headland", "unknown")
IN_ROW, HEADLAND, UNKNOWN = 0, 1, 2
NO_ROW = -1


@dataclass(frozen=True)
class SectionAxis:
    """The row axis of one (site, section): bearing (degrees clockwise from grid north, in
    [0, 180)) and the origin of the along / lateral coordinates."""

    site: str
    section: str
    bearing: float
    origin: tuple[float, float]
    inter_rows: list[int] = field(default_factory=list)   # the ids of its inter-rows
    sensor: str = ""                                      # whose runs it was found from


@dataclass(frozen=True)
class RowLabels:
    """One label per row of a store's table, in the table's order."""

    scan_id: np.ndarray      # str
    place: np.ndarray        # int8: IN_ROW, HEADLAND, UNKNOWN
    inter_row: np.ndarray    # int32: NO_ROW unless in_row
    pass_index: np.ndarray   # int32: the pass within its run, NO_ROW on the headland / unknown
    along: np.ndarray        # float64 m, along the section's row axis
    lateral: np.ndarray      # float64 m, across it
    heading: np.ndarray      # float64 degrees clockwise from north, NaN for a run of one scan
    axes: list[SectionAxis]
    unknown_runs: list[str]

    def for_table(self, table: pd.DataFrame) -> "RowLabels":
        """The labels of the rows of `table` (a selection of the store's table), by scan id."""
        pos = pd.Index(self.scan_id).get_indexer(table["scan_id"].astype(str).to_numpy())
        if (pos < 0).any():
            missing = table["scan_id"].to_numpy()[pos < 0][0]
            raise ValueError(f"scan {missing!r} has no row label")
        return RowLabels(self.scan_id[pos], self.place[pos], self.inter_row[pos],
                         self.pass_index[pos], self.along[pos], self.lateral[pos],
                         self.heading[pos], self.axes, self.unknown_runs)

    def inter_row_names(self) -> dict[int, str]:
        return {r: f"{a.section}/{k}" for a in self.axes for k, r in enumerate(a.inter_rows)}


def _axial_mean(angles: np.ndarray, weights: np.ndarray) -> float:
    """The mean of axes (radians, direction ignored), weighted."""
    c = np.sum(weights * np.cos(2 * angles))
    s = np.sum(weights * np.sin(2 * angles))
    return float(np.arctan2(s, c) / 2)


def _off_axis(angles: np.ndarray, axis: float) -> np.ndarray:
    """Degrees between each direction and the axis, either way along it (0..90)."""
    d = np.mod(np.degrees(angles - axis), 180.0)
    return np.minimum(d, 180.0 - d)


def runs_of(table: pd.DataFrame) -> list[tuple[tuple, np.ndarray]]:
    """(run key, table rows in time order) of every run."""
    out = []
    for key, rows in table.groupby(list(RUN_COLUMNS), sort=True).indices.items():
        rows = np.asarray(rows)
        order = np.argsort(table["timestamp"].to_numpy()[rows], kind="stable")
        out.append((key, rows[order]))
    return out


def _headings(xy: np.ndarray) -> np.ndarray:
    """Degrees clockwise from north of travel at each point (from its neighbours)."""
    n = len(xy)
    if n < 2:
        return np.full(n, np.nan)
    nxt = np.r_[np.arange(1, n), n - 1]
    prv = np.r_[0, np.arange(0, n - 1)]
    d = xy[nxt] - xy[prv]
    return np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360.0


def _section_axis(links: list[np.ndarray]) -> float:
    """The row axis (radians from the x = east axis) from every run's links (dx, dy)."""
    d = np.concatenate(links) if links else np.zeros((0, 2))
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 1e-6
    d, length = d[keep], length[keep]
    if not len(d):
        return float("nan")
    angles = np.arctan2(d[:, 1], d[:, 0])
    axis = _axial_mean(angles, length)
    near = _off_axis(angles, axis) <= ROW_AXIS_TOLERANCE_DEG
    return _axial_mean(angles[near], length[near]) if near.any() else axis


def _windows(along: np.ndarray, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each link (i, i + 1) of a run, the scans (a, b) around it whose chord first spans
    HEADING_WINDOW_M, grown one scan at a time on both sides (the link itself when it is that
    long; the run's ends bound it)."""
    n = len(along)
    a = np.arange(n - 1)
    b = a + 1
    for i in range(n - 1):
        lo, hi = i, i + 1
        while (np.hypot(along[hi] - along[lo], lateral[hi] - lateral[lo]) < HEADING_WINDOW_M
               and (lo > 0 or hi < n - 1)):
            lo, hi = max(lo - 1, 0), min(hi + 1, n - 1)
        a[i], b[i] = lo, hi
    return a, b


def _passes(along: np.ndarray, lateral: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) scan positions of each pass of one run (time order)."""
    n = len(along)
    if n < 2:
        return []
    a, b = _windows(along, lateral)
    chord = np.arctan2(lateral[b] - lateral[a], along[b] - along[a])
    link_ok = _off_axis(chord, 0.0) <= ROW_AXIS_TOLERANCE_DEG
    link_ok &= np.abs(np.diff(lateral)) <= LATERAL_JUMP_M
    out = []
    i = 0
    while i < n - 1:
        if not link_ok[i]:
            i += 1
            continue
        j = i
        while j < n - 1 and link_ok[j]:
            j += 1
        if np.ptp(along[i:j + 1]) >= MIN_PASS_M:
            out.append((i, j))
        i = j
    return out


def _groups(offsets: np.ndarray) -> np.ndarray:
    """Group index of each offset: sorted, split where neighbours lie more than ROW_GAP_M apart."""
    order = np.argsort(offsets, kind="stable")
    breaks = np.r_[0, np.cumsum(np.diff(offsets[order]) > ROW_GAP_M)]
    out = np.empty(len(offsets), np.int64)
    out[order] = breaks
    return out


def label_table(table: pd.DataFrame) -> RowLabels:
    """Row labels of every scan of `table` (a store's index table), as the module doc says:
    each sensor's scans from its own runs."""
    sensors = sorted(set(table["sensor"].astype(str)))
    if len(sensors) <= 1:
        return _label_sensor(table, sensors[0] if sensors else "")
    n = len(table)
    out = RowLabels(table["scan_id"].astype(str).to_numpy(), np.full(n, UNKNOWN, np.int8),
                    np.full(n, NO_ROW, np.int32), np.full(n, NO_ROW, np.int32), np.full(n, np.nan),
                    np.full(n, np.nan), np.full(n, np.nan), [], [])
    offset = 0
    for sensor in sensors:
        rows = np.flatnonzero(table["sensor"].astype(str).to_numpy() == sensor)
        part = _label_sensor(table.iloc[rows].reset_index(drop=True), sensor)
        ids = part.inter_row
        out.inter_row[rows] = np.where(ids == NO_ROW, NO_ROW, ids + offset)
        for name in ("place", "pass_index", "along", "lateral", "heading"):
            getattr(out, name)[rows] = getattr(part, name)
        out.axes.extend(SectionAxis(a.site, a.section, a.bearing, a.origin,
                                    [i + offset for i in a.inter_rows], a.sensor)
                        for a in part.axes)
        out.unknown_runs.extend(part.unknown_runs)
        offset += sum(len(a.inter_rows) for a in part.axes)
    return out


def _label_sensor(table: pd.DataFrame, sensor: str) -> RowLabels:
    """Row labels of the scans of `table`, all of one sensor's runs."""
    n = len(table)
    xy = table[["easting", "northing"]].to_numpy(np.float64)
    times = table["timestamp"].to_numpy(np.float64)
    place = np.full(n, HEADLAND, np.int8)
    inter_row = np.full(n, NO_ROW, np.int32)
    pass_index = np.full(n, NO_ROW, np.int32)
    along = np.full(n, np.nan)
    lateral = np.full(n, np.nan)
    heading = np.full(n, np.nan)
    runs = runs_of(table)
    for _, rows in runs:
        heading[rows] = _headings(xy[rows])
    axes: list[SectionAxis] = []
    unknown_runs: list[str] = []
    next_id = 0
    sections = sorted({(k[0], k[1]) for k, _ in runs})
    for site, section in sections:
        own = [rows for k, rows in runs if (k[0], k[1]) == (site, section)]
        keys = [k for k, _ in runs if (k[0], k[1]) == (site, section)]
        axis = _section_axis([np.diff(xy[r], axis=0) for r in own])
        origin = xy[np.concatenate(own)].mean(axis=0)
        if not np.isfinite(axis):
            axis = np.pi / 2
        u = np.array([np.cos(axis), np.sin(axis)])
        v = np.array([-np.sin(axis), np.cos(axis)])
        found = []   # (rows of the pass, the turn before it, the turn after it)
        for k, rows in enumerate(own):
            rel = xy[rows] - origin
            along[rows], lateral[rows] = rel @ u, rel @ v
            passes = _passes(along[rows], lateral[rows])
            if not passes:
                place[rows] = UNKNOWN
                unknown_runs.append("/".join(map(str, keys[k])))
            for p, (a, b) in enumerate(passes):
                pass_index[rows[a:b + 1]] = p
                # the scans of the turns before and after it, each ending on the other pass's end
                before = rows[passes[p - 1][1]:a][::-1] if p > 0 else None
                after = rows[b + 1:passes[p + 1][0] + 1] if p + 1 < len(passes) else None
                found.append((rows[a:b + 1], before, after))
        if not found:
            axes.append(SectionAxis(site, section, _bearing(axis), tuple(origin), [], sensor))
            continue
        offsets = np.array([np.median(lateral[r]) for r, _, _ in found])
        group = _groups(offsets)
        rows_all = np.concatenate(own)
        loose = rows_all[(pass_index[rows_all] == NO_ROW) & (place[rows_all] != UNKNOWN)]
        centres = np.array([np.median(offsets[group == g]) for g in range(group.max() + 1)])
        ends = _row_ends(found, group, xy, times, along, lateral)
        ids = list(range(next_id, next_id + int(group.max()) + 1))
        next_id += len(ids)
        for (r, _, _), g in zip(found, group):
            lo, hi = ends[g]
            inside = (along[r] >= lo) & (along[r] <= hi)
            place[r] = np.where(inside, IN_ROW, HEADLAND)
            inter_row[r] = np.where(inside, ids[g], NO_ROW)
            pass_index[r[~inside]] = NO_ROW
        # a scan outside every pass (its links left the line: sparse sampling) on an inter-row's
        # line and within its rows is in that inter-row
        nearest = np.abs(lateral[loose][:, None] - centres[None, :]).argmin(axis=1)
        lo_hi = np.array([ends[g] for g in range(len(ids))])[nearest]
        on_line = ((np.abs(lateral[loose] - centres[nearest]) <= LATERAL_JUMP_M)
                   & (along[loose] >= lo_hi[:, 0]) & (along[loose] <= lo_hi[:, 1]))
        place[loose[on_line]] = IN_ROW
        inter_row[loose[on_line]] = np.asarray(ids)[nearest[on_line]]
        axes.append(SectionAxis(site, section, _bearing(axis), tuple(map(float, origin)), ids,
                                sensor))
    return RowLabels(table["scan_id"].astype(str).to_numpy(), place, inter_row, pass_index,
                     along, lateral, heading, axes, unknown_runs)


def _bearing(axis: float) -> float:
    """Degrees clockwise from north, in [0, 180), of an axis given in radians from east."""
    return float((90.0 - np.degrees(axis)) % 180.0)


def _turn_point(rows: np.ndarray, turn: np.ndarray, at_end: bool, xy: np.ndarray, t: np.ndarray,
                along: np.ndarray, lateral: np.ndarray) -> tuple[int, float]:
    """(side, along-axis point) where the turn from a pass's end (`at_end`) or into its start
    began: `turn` holds the run's scans from the pass outward in time, ending on the other pass's
    end. Where the turn is sampled (no link of it longer than HEADING_WINDOW_M), the outermost
    point its scans reach; else, in the time between the two passes, at the pass's own speed, the
    robot drove on along the rows to that point, across them, and back to the other pass. Scans
    are kept a step from the last kept one, so that point lies within one step (the pass's longest
    link) beyond the outer of the two pass ends."""
    inner = rows[::-1] if at_end else rows
    end, other = inner[0], turn[-1]
    links = np.hypot(*np.diff(xy[inner], axis=0).T)
    outward = 1.0 if along[end] >= along[inner[1]] else -1.0
    chain = np.r_[end, turn]
    if len(turn) > 1 and np.hypot(*np.diff(xy[chain], axis=0).T).max() <= HEADING_WINDOW_M:
        return (1 if outward > 0 else 0), outward * float(np.max(outward * along[chain]))
    times = np.abs(np.diff(t[inner]))
    speed = float(np.sum(links) / np.sum(times)) if np.sum(times) > 0 else 0.0
    a1, a2 = outward * along[end], outward * along[other]
    path = speed * abs(t[other] - t[end])
    point = (path - abs(lateral[other] - lateral[end]) + a1 + a2) / 2
    point = float(np.clip(point, max(a1, a2), max(a1, a2) + links.max()))
    return (1 if outward > 0 else 0), outward * point


def _row_ends(found, group: np.ndarray, xy: np.ndarray, t: np.ndarray, along: np.ndarray,
              lateral: np.ndarray) -> dict[int, tuple[float, float]]:
    """(low, high) along-axis end of each inter-row's rows: ROW_END_MARGIN_M inside the median
    point where its and its neighbours' turns began at that end (`_turn_point`). An inter-row with no turn at
    an end borrows the nearest inter-row's end; with none at all that end is open."""
    n_groups = int(group.max()) + 1
    turns: list[list[list[float]]] = [[[], []] for _ in range(n_groups)]
    for (rows, before, after), g in zip(found, group):
        for turn, at_end in ((before, False), (after, True)):
            if turn is not None and len(turn) and len(rows) > 1:
                side, point = _turn_point(rows, turn, at_end, xy, t, along, lateral)
                turns[g][side].append(point)
    # with the neighbouring inter-rows' turns: a loop back into the same inter-row reaches
    # farther out than a turn into another
    pooled = [[sum((turns[h][side] for h in range(max(g - 1, 0), min(g + 2, n_groups))), [])
               for side in (0, 1)] for g in range(n_groups)]
    reach = [[None if not turns[g][side] else
              float(np.median(pooled[g][side])) + (ROW_END_MARGIN_M if side == 0 else -ROW_END_MARGIN_M)
              for side in (0, 1)] for g in range(n_groups)]
    ends = {}
    for g in range(n_groups):
        sides = []
        for side in (0, 1):
            donors = [h for h in range(n_groups) if reach[h][side] is not None]
            if not donors:
                sides.append(-np.inf if side == 0 else np.inf)
                continue
            h = min(donors, key=lambda h: (abs(h - g), h))
            sides.append(reach[h][side])
        ends[g] = (sides[0], sides[1])
    return ends
