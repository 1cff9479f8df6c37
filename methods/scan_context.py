"""`scan_context`: the Scan Context polar height descriptor (Kim & Kim, IROS 2018), in vectorised numpy.

Each cloud is voxel-downsampled (mean per voxel, as Open3D's voxel_down_sample), then binned into a
rings x sectors polar grid around the sensor; a bin holds max(0, z + sensor_height) over at most the
first `max_points_per_cell` points that fall in it (empty bins 0). Points at horizontal range
>= max_range are dropped (the reference Python clamps them into the last ring instead; vinebench's
preprocessing keeps range < 60 m anyway).

Two scorings:
- default: the paper's, cosine similarity of the flattened rings x sectors matrix.
- variant "shift": the original Scan Context search. The descriptor is the ring key followed by the
  flattened matrix; `rank` takes ring-key nearest neighbours as candidates and re-ranks them by the
  column-shift distance (see `shift_distances`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from vinebench.errors import VinebenchError
from vinebench.eval.ranking import top_k
from vinebench.methods.base import MethodEntry, MethodMeta, Progress, embed_each

_CHUNK_BYTES = 64 << 20
RING_KEYS = ("mean", "occupancy")
SCORINGS = ("cosine", "shift")

META = MethodMeta(
    name="scan_context", family="handcrafted", learned=False, dim=20 * 60, similarity="cosine",
    citation="Kim and Kim, Scan Context: Egocentric Spatial Descriptor for Place Recognition within "
             "3D Point Cloud Map, IROS 2018",
    description="Polar max-height grid; cosine of the flattened grid, or (variant shift) ring-key "
                "candidates re-ranked by the column-shift distance",
)


class _Scratch:
    """Arrays reused from cloud to cloud by one thread. Fresh large arrays page-fault on first touch,
    which took about a third of the run time."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def __call__(self, name: str, shape: int | tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
        shape = (shape,) if isinstance(shape, int) else shape
        size = math.prod(shape)
        buf = self._arrays.get(name)
        if buf is None or buf.size < size:
            buf = self._arrays[name] = np.empty(max(size, 1), dtype)
        return buf[:size].reshape(shape)


_ARANGE = np.arange(0)


def _arange(n: int) -> np.ndarray:
    global _ARANGE
    if len(_ARANGE) < n:
        _ARANGE = np.arange(max(n, 2 * len(_ARANGE)))
        _ARANGE.flags.writeable = False
    return _ARANGE[:n]


def _voxel_means(cols: np.ndarray, voxel: float, scratch: _Scratch) -> np.ndarray:
    """(C, M) means per occupied voxel of (C, N) float64 columns whose first three are x, y, z, ordered
    by voxel index (x, then y, then z); a view into `scratch`."""
    n = cols.shape[1]
    if n == 0 or not voxel:
        return cols
    ref = np.subtract(cols[:3], (cols[:3].min(axis=1) - voxel / 2)[:, None], out=scratch("ref", (3, n)))
    ref /= voxel
    idx = scratch("idx", (3, n), np.int64)
    np.copyto(idx, ref, casting="unsafe")  # truncation is floor here: ref >= 0.5
    dims = [int(d) + 1 for d in idx.max(axis=1)]
    bits = (n - 1).bit_length()
    if math.prod(dims) << bits < 1 << 62:
        # Sorting (voxel key, point index) packed in one int64 is much faster than an argsort.
        key = idx[0]
        key *= dims[1]
        key += idx[1]
        key *= dims[2]
        key += idx[2]
        key <<= bits
        key |= _arange(n)
        key.sort()
        order = np.bitwise_and(key, (1 << bits) - 1, out=idx[1])
        key >>= bits
        new = np.not_equal(key[1:], key[:-1], out=scratch("new", n - 1, np.bool_))
    else:
        order = np.lexsort(idx[::-1])
        new = (np.diff(idx[:, order], axis=1) != 0).any(axis=0)
    voxel_of = scratch("voxel_of", n, np.int64)
    voxel_of[0] = 0
    np.cumsum(new, out=voxel_of[1:])
    m = int(voxel_of[-1]) + 1
    means = scratch("means", (len(cols), m))
    if m == n:  # one point per voxel: the means are the points
        for c, out in zip(cols, means):
            np.take(c, order, out=out)
        return means
    gathered = scratch("gathered", n)
    for c, out in zip(cols, means):
        # bincount adds each voxel's points in input order, as Open3D does.
        out[:] = np.bincount(voxel_of, weights=np.take(c, order, out=gathered))
    means /= np.bincount(voxel_of).astype(np.float64)
    return means


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """(M, C) float64 mean of the points in each occupied voxel, ordered by voxel index (x, then y, z).

    The grid is Open3D's: voxel index floor((p - (min(p) - voxel / 2)) / voxel) on x, y, z; every column
    of `points` is averaged. Open3D returns the same points, in hash-map order.
    """
    cols = np.array(np.asarray(points).T, dtype=np.float64, order="C")
    return np.ascontiguousarray(_voxel_means(cols, voxel, _Scratch()).T)


def scan_context(cloud: np.ndarray, rings: int = 20, sectors: int = 60, max_range: float = 60.0,
                 sensor_height: float = 2.0, voxel: float | None = 0.1, max_points_per_cell: int = 500,
                 scratch: _Scratch | None = None) -> np.ndarray:
    """The (rings, sectors) float64 Scan Context matrix of one (N, 3+) cloud of finite points."""
    scratch = scratch or _Scratch()
    cloud = np.asarray(cloud)
    if cloud.ndim != 2 or cloud.shape[1] < 3:
        raise VinebenchError(f"scan_context needs an (N, 3+) cloud of x, y, z[, ...], not shape "
                             f"{cloud.shape}")
    if not np.isfinite(cloud[:, :3]).all():
        bad = int((~np.isfinite(cloud[:, :3]).all(axis=1)).sum())
        raise VinebenchError(f"scan_context: {bad} of the cloud's {len(cloud)} points have a NaN or "
                             "infinite coordinate; drop them first (vinebench.data.clouds.clean_cloud "
                             "does, as every run does)")
    xyz = scratch("xyz", (3, len(cloud)))
    np.copyto(xyz, cloud[:, :3].T)
    x, y, z = _voxel_means(xyz, voxel or 0.0, scratch)
    m = len(x)
    # Bins are half-open [lo, hi): a point exactly on a ring boundary goes to the outer ring, one
    # exactly on a sector boundary to the sector counter-clockwise of it (arctan2 gives 180 for (-1, 0)
    # and (-1, -0.0), 0 for (1, -0.0) and for the origin). The reference Python nudges x == 0 or y == 0
    # to 0.001, which puts points on the axes one sector clockwise of where they land here. The clamps
    # only catch float rounding just below max_range and just below 360 degrees.
    r = np.multiply(x, x, out=scratch("r", m))
    tmp = np.multiply(y, y, out=scratch("tmp", m))
    r += tmp
    np.sqrt(r, out=r)
    np.divide(r, max_range, out=tmp)
    tmp *= rings
    cell = scratch("cell", m, np.int64)
    np.copyto(cell, tmp, casting="unsafe")
    np.minimum(cell, rings - 1, out=cell)
    flag = np.greater_equal(r, max_range, out=scratch("flag", m, np.bool_))
    np.copyto(cell, rings, where=flag)  # dropped: an extra row of cells, cut off below
    cell *= sectors
    angle = np.arctan2(y, x, out=tmp)
    np.degrees(angle, out=angle)
    np.add(angle, 360.0, out=angle, where=np.less(angle, 0.0, out=flag))
    angle /= 360.0 / sectors
    sector = scratch("sector", m, np.int64)
    np.copyto(sector, angle, casting="unsafe")
    np.minimum(sector, sectors - 1, out=sector)
    cell += sector
    height = np.add(z, sensor_height, out=r)
    counts = np.bincount(cell, minlength=(rings + 1) * sectors)
    if counts[:rings * sectors].max() > max_points_per_cell:
        order = np.argsort(cell, kind="stable")
        within = _arange(m) - (np.cumsum(counts) - counts)[cell[order]]
        kept = order[within < max_points_per_cell]
        cell, height = cell[kept], height[kept]
    # Starting from 0 makes each bin max(0, highest z + sensor_height), and empty bins 0.
    out = np.zeros((rings + 1) * sectors)
    np.maximum.at(out, cell, height)
    return out[:rings * sectors].reshape(rings, sectors)


def ring_key(matrix: np.ndarray, kind: str = "mean") -> np.ndarray:
    """Per-ring mean of the bins, or ("occupancy") the share of non-zero bins; over the last axis."""
    if kind == "mean":
        return matrix.mean(axis=-1)
    if kind == "occupancy":
        return (matrix > 0).mean(axis=-1)
    raise VinebenchError(f"unknown ring_key {kind!r}; use one of {RING_KEYS}")


def _unit_columns(matrices: np.ndarray) -> np.ndarray:
    """Scale each column of (..., rings, sectors) float64 matrices to unit norm, in place; empty
    columns stay 0."""
    norm = np.linalg.norm(matrices, axis=-2, keepdims=True)
    norm[norm == 0] = 1.0
    matrices /= norm
    return matrices


def _diagonals(sectors: int) -> np.ndarray:
    """Flat indices into a (sectors, sectors) matrix: [s, j] -> element (j, (j + s) % sectors)."""
    j = np.arange(sectors)
    return j[None, :] * sectors + (j[None, :] + j[:, None]) % sectors


def _shift_distances(q: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(B, K) distances of (B, rings, sectors) queries to (B, K, rings, sectors) candidates, both with
    unit (or zero) columns."""
    b, k, _, sectors = c.shape
    diag = _diagonals(sectors)
    # cos[b, k, j, l]: query column j against candidate column l, 0 when either is empty.
    cos = np.matmul(q.transpose(0, 2, 1)[:, None], c).reshape(b, k, sectors * sectors)
    cos_sum = np.take(cos, diag, axis=-1).sum(axis=-1)
    # shared[b, k, s]: columns j non-empty in the query and at (j + s) % sectors in the candidate.
    q_on = (q != 0).any(axis=-2)
    c_on = (c != 0).any(axis=-2)
    shared = np.take(c_on, diag % sectors, axis=-1) @ q_on[:, None, :, None].astype(np.float64)
    shared = shared[..., 0]
    mean_cos = np.divide(cos_sum, shared, out=np.zeros_like(cos_sum), where=shared > 0)
    return np.where(shared > 0, 1.0 - mean_cos, 1.0).min(axis=-1)


def shift_distances(query: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Scan Context distance of one (rings, sectors) query to each of (K, rings, sectors) candidates.

    For each column shift s, compare query column j with candidate column (j + s) % sectors; over the
    columns non-empty (non-zero norm) in both, average 1 - cosine, or take 1 when there are none; the
    distance is the minimum over shifts.
    """
    q = _unit_columns(np.array(query, dtype=np.float64))
    c = _unit_columns(np.array(candidates, dtype=np.float64))
    return _shift_distances(q[None], c[None])[0]


def _workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class ScanContext:
    """Scan Context scored by cosine of the flattened matrix."""

    def __init__(self, config: dict[str, Any]):
        self.config = dict(config)
        self.rings = int(config["rings"])
        self.sectors = int(config["sectors"])
        self.meta = dataclasses.replace(META, dim=self.rings * self.sectors)
        if config["ring_key"] not in RING_KEYS:
            raise VinebenchError(f"unknown ring_key {config['ring_key']!r}; use one of {RING_KEYS}")

    def matrix(self, cloud: np.ndarray, scratch: _Scratch | None = None) -> np.ndarray:
        c = self.config
        return scan_context(cloud, self.rings, self.sectors, float(c["max_range"]),
                            float(c["sensor_height"]), c["voxel"], int(c["max_points_per_cell"]),
                            scratch)

    def describe(self, cloud: np.ndarray, scratch: _Scratch | None = None) -> np.ndarray:
        return self.matrix(cloud, scratch).ravel().astype(np.float32)

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        local = threading.local()

        def describe(cloud: np.ndarray) -> np.ndarray:
            if not hasattr(local, "scratch"):
                local.scratch = _Scratch()
            return self.describe(cloud, local.scratch)

        # Most numpy loops release the GIL: on a quiet 2-core machine two threads gave about 1.5x.
        return embed_each(describe, clouds, self.meta.dim, progress, threads=_workers())


class ScanContextShift(ScanContext):
    """Scan Context with the original search: ring-key candidates re-ranked by the shift distance."""

    def __init__(self, config: dict[str, Any]):
        super().__init__(config)
        self.meta = dataclasses.replace(
            self.meta, dim=self.rings + self.rings * self.sectors,
            description="Ring key then flattened polar max-height grid; ranked by ring-key candidates "
                        "re-ranked with the column-shift distance")

    def describe(self, cloud: np.ndarray, scratch: _Scratch | None = None) -> np.ndarray:
        m = self.matrix(cloud, scratch)
        return np.concatenate([ring_key(m, self.config["ring_key"]), m.ravel()]).astype(np.float32)

    def _split(self, descriptors: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
        d = np.array(descriptors, dtype=np.float64)
        if d.ndim != 2 or d.shape[1] != self.meta.dim:
            raise VinebenchError(f"{what} descriptors have shape {d.shape}; scan_context (shift) with "
                                 f"{self.rings} rings and {self.sectors} sectors needs "
                                 f"(N, {self.meta.dim})")
        return d[:, :self.rings], d[:, self.rings:].reshape(len(d), self.rings, self.sectors)

    def rank(self, database: np.ndarray, queries: np.ndarray, k: int) -> np.ndarray:
        db_key, db_sc = self._split(database, "database")
        q_key, q_sc = self._split(queries, "query")
        k = min(k, len(db_key))
        if len(q_key) == 0 or k == 0:
            return np.zeros((len(q_key), k), dtype=np.int64)
        n_cand = min(max(int(self.config["candidates"]), k), len(db_key))
        db_unit, q_unit = _unit_columns(db_sc), _unit_columns(q_sc)
        out = np.empty((len(q_key), k), dtype=np.int64)
        key_rows = max(1, _CHUNK_BYTES // (8 * db_key.size))
        # Up to four (rows, n_cand, sectors, sectors) float64 arrays per chunk of the shift search.
        shift_rows = max(1, _CHUNK_BYTES // (32 * n_cand * self.sectors ** 2))
        for start in range(0, len(q_key), key_rows):
            chunk = q_key[start:start + key_rows]
            d2 = ((chunk[:, None, :] - db_key[None, :, :]) ** 2).sum(axis=-1)
            cands = top_k(-d2, n_cand)  # exact ring-key neighbours, ties by lower index
            for sub in range(0, len(cands), shift_rows):
                cand = cands[sub:sub + shift_rows]
                q0 = start + sub
                dist = _shift_distances(q_unit[q0:q0 + len(cand)], db_unit[cand])
                # Sort by distance, ties by lower database index.
                order = np.lexsort((cand, dist), axis=-1)
                out[q0:q0 + len(cand)] = np.take_along_axis(cand, order[:, :k], axis=1)
        return out


def _build(config: dict[str, Any]) -> ScanContext:
    if config["scoring"] not in SCORINGS:
        raise VinebenchError(f"unknown scan_context scoring {config['scoring']!r}; "
                             f"use one of {SCORINGS}")
    return ScanContextShift(config) if config["scoring"] == "shift" else ScanContext(config)


ENTRY = MethodEntry(
    meta=META, factory=_build,
    defaults={"rings": 20, "sectors": 60, "max_range": 60.0, "sensor_height": 2.0, "voxel": 0.1,
              "max_points_per_cell": 500, "ring_key": "mean", "candidates": 50, "scoring": "cosine"},
    variants={"shift": {"scoring": "shift"}},
)
