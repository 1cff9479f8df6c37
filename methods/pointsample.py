"""The 4,096-point input of the point-based networks (PointNetVLAD, LPD-Net), deterministic.

The original networks read submaps of exactly 4,096 points, zero-mean and inside [-1, 1]. A LiDAR
scan becomes one in four steps:
1. filter: drop a point when any of x, y, z is exactly 0 (`drop_zero`) and keep horizontal range
   sqrt(x^2 + y^2) < `max_range` metres, as the Minkowski preprocessing does (docs/reference.md section 1);
2. voxel grid toward `points`: when more points remain, bisect the voxel edge (on a log scale) for
   the largest edge whose grid still has at least `points` occupied voxels, and keep each voxel's
   centroid: an even spread over the scene instead of the sensor's dense near field;
3. exactly `points`: a pick of `points` of the voxel centroids without replacement, or, from a
   smaller cloud, all of its points plus repeats of some of them; both drawn from
   numpy.random.default_rng(`seed`), so the same cloud always gives the same points;
4. centre and scale: subtract the centroid, divide by the largest absolute coordinate (one scale for
   all three axes, so shapes and angles survive): every coordinate in [-1, 1], the extreme at +-1.

A cloud with a NaN or infinite coordinate, with fewer than MIN_POINTS points left after the filter,
or whose points all coincide, raises DataError.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from vinebench.errors import DataError
from vinebench.preprocess import Preprocessing

MIN_POINTS = 10
_SEARCH_STEPS = 40    # bisection steps at most; each halves the log-range of the voxel edge
_SEARCH_SLACK = 1.02  # stop once the grid holds at most 2 % more voxels than wanted


@dataclass(frozen=True)
class PointSampling:
    points: int = 4096
    drop_zero: bool = True
    max_range: float | None = 60.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.points, int) or self.points < 1:
            raise DataError(f"points must be a positive integer, not {self.points!r}")
        if self.max_range is not None and not self.max_range > 0:
            raise DataError(f"max_range must be positive or None, not {self.max_range}")
        if not isinstance(self.seed, int):
            raise DataError(f"seed must be an integer, not {self.seed!r}")

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> PointSampling:
        """The settings named in a method config (other keys are ignored)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in config.items() if k in names})

    def as_config(self) -> dict[str, Any]:
        return asdict(self)

    def __call__(self, cloud: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """(points, 3) float32 in [-1, 1]; `rng` replaces the seeded pick (training draws)."""
        xyz = self.filtered(cloud)
        if len(xyz) > self.points:
            xyz = voxel_centroids(xyz, voxel_size_for(xyz, self.points))
        rng = np.random.default_rng(self.seed) if rng is None else rng
        return centred_unit(exactly(xyz, self.points, rng))

    def filtered(self, cloud: np.ndarray) -> np.ndarray:
        """(M, 3) float64 xyz kept by the zero and range filters; refuses NaN and tiny clouds."""
        cloud = np.asarray(cloud)
        if cloud.ndim != 2 or cloud.shape[1] < 3:
            raise DataError(f"a cloud must be an (N, 3+) array of x, y, z[, ...], not shape "
                            f"{cloud.shape}")
        bad = int((~np.isfinite(cloud[:, :3])).any(axis=1).sum())
        if bad:
            raise DataError(f"the cloud has {bad} of {len(cloud)} points with a NaN or infinite "
                            f"coordinate: drop them first (vinebench.data.clouds.clean_cloud does)")
        xyz = Preprocessing(drop_zero=self.drop_zero, max_range=self.max_range,
                            normalise=False).filter(cloud)
        if len(xyz) < MIN_POINTS:
            rules = (["no zero coordinate"] if self.drop_zero else []) + (
                [f"within {self.max_range:g} m"] if self.max_range is not None else [])
            kept = f" ({', '.join(rules)})" if rules else ""
            raise DataError(f"the cloud has {len(xyz)} usable points{kept} of {len(cloud)}; "
                            f"at least {MIN_POINTS} are needed to pick {self.points}")
        return xyz


def voxel_keys(xyz: np.ndarray, size: float) -> np.ndarray:
    """One int64 key per point: its voxel of edge `size` on a grid anchored at the cloud's minimum."""
    cells = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]


def occupied(xyz: np.ndarray, size: float) -> int:
    keys = np.sort(voxel_keys(xyz, size))
    return int(np.count_nonzero(np.diff(keys))) + 1


def voxel_size_for(xyz: np.ndarray, target: int) -> float:
    """The voxel edge of the bisection: the largest edge found whose grid has >= `target` voxels.

    The count does not fall strictly with the edge, so this is a largest such edge along the search,
    not always the global one; the search is deterministic. When even the finest grid holds fewer
    than `target` voxels (many coinciding points), that finest edge is returned.
    """
    extent = float(np.ptp(xyz, axis=0).max())
    if extent == 0:
        return 1.0
    # 2^20 cells per axis at the finest keep the keys within int64; the coarsest has <= 8
    lo, hi = extent * 2.0**-20, extent
    if occupied(xyz, lo) <= target:
        return lo
    for _ in range(_SEARCH_STEPS):
        mid = float(np.sqrt(lo * hi))
        n = occupied(xyz, mid)
        if n >= target:
            lo = mid
            if n <= target * _SEARCH_SLACK:
                break
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-6:
            break
    return lo


def voxel_centroids(xyz: np.ndarray, size: float) -> np.ndarray:
    """(V, 3) centroid of each occupied voxel, in voxel key order."""
    _, inverse, counts = np.unique(voxel_keys(xyz, size), return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=xyz[:, a], minlength=len(counts))
                     for a in range(3)], axis=1)
    return sums / counts[:, None]


def exactly(xyz: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` rows of `xyz`: a pick without replacement, or every row plus repeats drawn with one."""
    m = len(xyz)
    if m >= n:
        return xyz[np.sort(rng.choice(m, n, replace=False))]
    return np.concatenate([xyz, xyz[np.sort(rng.choice(m, n - m, replace=True))]])


def centred_unit(xyz: np.ndarray) -> np.ndarray:
    centred = xyz - xyz.mean(axis=0)
    scale = float(np.abs(centred).max())
    if scale == 0:
        raise DataError(f"all {len(xyz)} points of the cloud coincide: it has no shape to describe")
    return (centred / scale).astype(np.float32)
