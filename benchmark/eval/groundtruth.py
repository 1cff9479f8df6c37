"""Ground truth: the database scans within the positive radius of each query."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from sklearn.neighbors import KDTree

_BRUTE_FORCE_PAIRS = 4_000_000  # (query, database scan) distances above which a KD-tree is faster

if TYPE_CHECKING:
    import pandas as pd

    from vinebench.protocols.base import Split


def true_matches(db_xy: np.ndarray, query_xy: np.ndarray, radius: float) -> list[np.ndarray]:
    """For each query, the sorted indices of database positions within `radius` (inclusive)."""
    db_xy = np.asarray(db_xy, dtype=np.float64).reshape(-1, 2)
    query_xy = np.asarray(query_xy, dtype=np.float64).reshape(-1, 2)
    if len(query_xy) == 0:
        return []
    if len(db_xy) == 0:
        return [np.zeros(0, dtype=np.int64) for _ in range(len(query_xy))]
    # UTM coordinates are large; centre them so the distances keep their precision.
    origin = db_xy.mean(axis=0)
    db_c, q_c = db_xy - origin, query_xy - origin
    if len(db_xy) * len(query_xy) > _BRUTE_FORCE_PAIRS:
        found = KDTree(db_c).query_radius(q_c, r=radius)
        return [np.sort(f).astype(np.int64) for f in found]
    # The tree's test, without its per-call overhead: dx^2 + dy^2 <= r^2, summed in that order.
    dx = q_c[:, None, 0] - db_c[None, :, 0]
    dy = q_c[:, None, 1] - db_c[None, :, 1]
    query, index = np.nonzero(dx * dx + dy * dy <= radius * radius)
    index = index.astype(np.int64)
    bounds = np.searchsorted(query, np.arange(len(query_xy) + 1)).tolist()
    return [index[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def leakage(table: pd.DataFrame, split: Split) -> float | None:
    """Share of the split's queries that have a training scan within the positive radius."""
    queries = np.unique(np.concatenate([p.queries for p in split.pairs]))
    if len(split.train) == 0 or len(queries) == 0:
        return None if len(queries) == 0 else 0.0
    xy = table[["easting", "northing"]].to_numpy(np.float64)
    near = true_matches(xy[split.train], xy[queries], split.positive_radius)
    return float(np.mean([len(n) > 0 for n in near]))
