"""Realism statistics of a dataset store's scans: what a sensor between vine rows sees.

Computed from the scans alone, so they hold for a real store as for a synthetic twin, per
(month, sensor, section):

- `lateral_10m_share`: the share of returns more than 10 m off the row axis (|y| > 10 m in the
  sensor frame, x forward), and `far_off_axis_share`: the share more than 10 m away and more than
  12 degrees off the axis. Between 2 m rows under a summer canopy a ray leaves the inter-row only
  close to the row axis, so on real data both are small;
- Scan Context occupancy, with the method's own grid (vinebench.methods.scan_context defaults: 20
  rings x 60 sectors out to 60 m, 0.1 m voxels): the share of non-empty bins overall, and among
  the bins wholly more than 3 m away and more than 12 degrees off the row axis;
- a histogram of horizontal ranges (RANGE_EDGES, plus beyond the last edge);
- returns per scan (median, 10th and 90th percentiles).

Returns are the points with finite, not all-zero coordinates. The sensor frame's x axis is the
row axis only while the robot drives along a row: where the row bearing is known (a synthetic
twin's rows run north-south; `row_bearing` for a real store) only scans whose heading, taken from
the run's track, lies within HEADING_TOLERANCE of it are used, else every scan; each group says
which (`scans_selected`). Scans are sampled deterministically: every `every`-th selected scan of
each run, in time order, and at most `max_scans` per group, spread evenly over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RANGE_EDGES = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0, 80.0)
OFF_AXIS_Y = 10.0          # m: "beyond 10 m off the row axis"
NEAR_M = 3.0               # m: Scan Context bins nearer than this are left out of the far share
OFF_AXIS_DEG = 12.0        # degrees: ... and bins closer than this to the row axis
HEADING_TOLERANCE = 10.0   # degrees between a scan's heading and the row axis
# The synthetic twins' rows run north-south (vinebench.synth.layout.Block).
SYNTH_ROW_BEARING = 0.0


@dataclass(frozen=True)
class GridSpec:
    """The Scan Context grid the occupancy is measured on."""

    rings: int = 20
    sectors: int = 60
    max_range: float = 60.0
    sensor_height: float = 2.0
    voxel: float | None = 0.1
    max_points_per_cell: int = 500

    @classmethod
    def of_method(cls) -> "GridSpec":
        """The grid of vinebench's scan_context method, as configured there."""
        from vinebench.methods.scan_context import ENTRY

        d = ENTRY.defaults
        return cls(int(d["rings"]), int(d["sectors"]), float(d["max_range"]),
                   float(d["sensor_height"]), d["voxel"], int(d["max_points_per_cell"]))


def _to_axis(angle: np.ndarray) -> np.ndarray:
    """Degrees from each angle to the nearer direction of the row axis."""
    a = np.mod(angle, 180.0)
    return np.minimum(a, 180.0 - a)


def far_off_axis_bins(grid: GridSpec, near_m: float = NEAR_M,
                      off_deg: float = OFF_AXIS_DEG) -> np.ndarray:
    """(rings, sectors) bool: bins whose inner edge is at least `near_m` from the sensor and
    whose whole sector lies at least `off_deg` from the row axis (0 and 180 degrees)."""
    ring_inner = np.arange(grid.rings) * grid.max_range / grid.rings
    width = 360.0 / grid.sectors
    lo = np.arange(grid.sectors) * width
    hi = lo + width
    # A sector's distance to the axis is 0 when it reaches 0 or 180 degrees (edges included),
    # else that of its nearer edge.
    reaches_axis = np.ceil(lo / 180.0 - 1e-9) * 180.0 <= hi + 1e-9
    off = np.where(reaches_axis, 0.0, np.minimum(_to_axis(lo), _to_axis(hi)))
    return (ring_inner[:, None] >= near_m - 1e-9) & (off[None, :] >= off_deg - 1e-9)


def returns_of(cloud: np.ndarray) -> np.ndarray:
    """(N, 3) float64 xyz of the cloud's returns: finite points not at the origin."""
    xyz = np.asarray(cloud)[:, :3].astype(np.float64)
    keep = np.isfinite(xyz).all(axis=1) & (xyz != 0).any(axis=1)
    return xyz[keep]


@dataclass
class CloudStats:
    """What one scan contributes to its group's statistics."""

    returns: int
    lateral: int                  # returns with |y| > OFF_AXIS_Y
    far_off_axis: int             # returns beyond OFF_AXIS_Y in range and OFF_AXIS_DEG off axis
    range_counts: np.ndarray      # len(RANGE_EDGES) bins: one per interval, then beyond
    bins_non_empty: int
    far_bins_non_empty: int


def cloud_stats(cloud: np.ndarray, grid: GridSpec, far: np.ndarray) -> CloudStats:
    """Statistics of one cloud in its sensor frame (x along the row)."""
    from vinebench.methods.scan_context import scan_context

    xyz = returns_of(cloud)
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    edges = np.r_[np.asarray(RANGE_EDGES), np.inf]
    counts = np.histogram(r, bins=edges)[0]
    if len(xyz):
        matrix = scan_context(xyz, grid.rings, grid.sectors, grid.max_range, grid.sensor_height,
                              grid.voxel, grid.max_points_per_cell)
        occupied = matrix > 0
    else:
        occupied = np.zeros((grid.rings, grid.sectors), bool)
    off_deg = np.degrees(np.arctan2(np.abs(xyz[:, 1]), np.abs(xyz[:, 0])))
    return CloudStats(len(xyz), int((np.abs(xyz[:, 1]) > OFF_AXIS_Y).sum()),
                      int(((r > OFF_AXIS_Y) & (off_deg > OFF_AXIS_DEG)).sum()), counts,
                      int(occupied.sum()), int((occupied & far).sum()))


def run_headings(easting: np.ndarray, northing: np.ndarray) -> np.ndarray:
    """Bearing (degrees clockwise from north) of travel at each scan of one run in time order,
    from its neighbours on the track (one-sided at the ends); NaN for a run of one scan."""
    n = len(easting)
    if n < 2:
        return np.full(n, np.nan)
    e, nn = np.asarray(easting, float), np.asarray(northing, float)
    nxt = np.r_[np.arange(1, n), n - 1]
    prv = np.r_[0, np.arange(0, n - 1)]
    return np.degrees(np.arctan2(e[nxt] - e[prv], nn[nxt] - nn[prv])) % 360.0


def along_axis(bearing: np.ndarray, row_bearing: float, tolerance: float = HEADING_TOLERANCE
               ) -> np.ndarray:
    """Whether each bearing lies within `tolerance` degrees of the row axis, either way along it."""
    d = np.mod(np.asarray(bearing) - row_bearing, 180.0)
    return np.minimum(d, 180.0 - d) <= tolerance


def select_scans(table, row_bearing: float | None, every: int, max_scans: int | None
                 ) -> tuple[list[int], int]:
    """(rows of `table` to measure, how many scans passed the heading test) for one group, the
    rows sampled as the module doc says."""
    picked, passed = [], 0
    for _, run in table.groupby(["site", "section", "campaign", "run", "sensor"], sort=True):
        run = run.sort_values("timestamp", kind="stable")
        rows = run.index.to_numpy()
        if row_bearing is not None:
            ok = along_axis(run_headings(run["easting"].to_numpy(), run["northing"].to_numpy()),
                            row_bearing)
            rows = rows[ok]
        passed += len(rows)
        picked.extend(int(r) for r in rows[::max(int(every), 1)])
    if max_scans is not None and len(picked) > max_scans:
        at = np.linspace(0, len(picked) - 1, max_scans).round().astype(int)
        picked = [picked[i] for i in at]
    return picked, passed


def _percentile(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else 0.0


def group_stats(stats: list[CloudStats], far: np.ndarray) -> dict:
    """The statistics of a group of scans (shares pooled over the group's returns and bins)."""
    returns = np.array([s.returns for s in stats], dtype=np.int64)
    total = int(returns.sum())
    counts = np.sum([s.range_counts for s in stats], axis=0) if stats else np.zeros(
        len(RANGE_EDGES), np.int64)
    n_bins = far.size * len(stats)
    n_far = int(far.sum()) * len(stats)
    labels = [f"{a:g}-{b:g}" for a, b in zip(RANGE_EDGES[:-1], RANGE_EDGES[1:])]
    labels.append(f">{RANGE_EDGES[-1]:g}")

    def share(k: int, n: int) -> float | None:
        return round(k / n, 4) if n else None

    return {
        "scans_measured": len(stats),
        "returns_per_scan": {"median": _percentile(returns, 50), "p10": _percentile(returns, 10),
                             "p90": _percentile(returns, 90)},
        "lateral_10m_share": share(sum(s.lateral for s in stats), total),
        "far_off_axis_share": share(sum(s.far_off_axis for s in stats), total),
        "bins_non_empty": share(sum(s.bins_non_empty for s in stats), n_bins),
        "far_off_axis_bins_non_empty": share(sum(s.far_bins_non_empty for s in stats), n_far),
        "range_histogram": {lab: share(int(c), total) for lab, c in zip(labels, counts)},
    }


def first_campaigns(table) -> dict[int, str]:
    """The first campaign of each month the table holds, by month."""
    first = table.groupby("month")["date"].min()
    out = {}
    for month, date in first.items():
        out[int(month)] = str(table.loc[(table["month"] == month) & (table["date"] == date),
                                        "campaign"].iloc[0])
    return out


def scan_statistics(store, *, row_bearing: float | None = None, every: int = 1,
                    max_scans: int | None = None, grid: GridSpec | None = None,
                    progress=None) -> list[dict]:
    """One dict per (month, sensor, section) of the store's first campaign of each month, in
    that order, and per (month, sensor) a section "all" pooling them where there are several;
    `row_bearing` as the module doc says (None: every scan)."""
    grid = grid or GridSpec.of_method()
    far = far_off_axis_bins(grid)
    t = store.table
    groups = []
    for month, campaign in sorted(first_campaigns(t).items()):
        sub = t[t["campaign"] == campaign]
        for sensor, by_sensor in sub.groupby("sensor", sort=True):
            pooled: list[CloudStats] = []
            counts = [0, 0]
            sections = sorted(by_sensor["section"].unique())
            for section in sections:
                g = by_sensor[by_sensor["section"] == section]
                rows, passed = select_scans(g, row_bearing, every, max_scans)
                stats = []
                for row in rows:
                    stats.append(cloud_stats(store.cloud(row), grid, far))
                    if progress is not None:
                        progress(1)
                pooled += stats
                counts[0] += len(g)
                counts[1] += passed
                groups.append(_group(month, campaign, sensor, section, len(g), passed,
                                     row_bearing, stats, far))
            if len(sections) > 1:
                groups.append(_group(month, campaign, sensor, "all", counts[0], counts[1],
                                     row_bearing, pooled, far))
    return groups


def _group(month, campaign, sensor, section, scans, passed, row_bearing, stats, far) -> dict:
    return {"month": int(month), "campaign": campaign, "sensor": sensor, "section": section,
            "scans": int(scans), "scans_selected": int(passed),
            "selection": "all" if row_bearing is None else "along_row",
            **group_stats(stats, far)}


def planned_scans(store, *, row_bearing: float | None, every: int, max_scans: int | None) -> int:
    """How many scans `scan_statistics` will read (for a progress bar)."""
    t = store.table
    n = 0
    for month, campaign in first_campaigns(t).items():
        for _, g in t[t["campaign"] == campaign].groupby(["sensor", "section"]):
            n += len(select_scans(g, row_bearing, every, max_scans)[0])
    return n


def definitions(grid: GridSpec) -> dict:
    """The constants the statistics use, for the JSON document."""
    far = far_off_axis_bins(grid)
    return {"rings": grid.rings, "sectors": grid.sectors, "max_range_m": grid.max_range,
            "voxel_m": grid.voxel, "far_bins": int(far.sum()), "near_m": NEAR_M,
            "off_axis_deg": OFF_AXIS_DEG, "off_axis_y_m": OFF_AXIS_Y,
            "heading_tolerance_deg": HEADING_TOLERANCE, "range_edges_m": list(RANGE_EDGES)}

