"""Exact nearest-neighbour ranking of queries against a database, in bounded memory.

Ties are broken by database index, so a ranking is a pure function of the descriptors.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vinebench.errors import VinebenchError

SIMILARITIES = ("euclidean", "cosine")
_CHUNK_BYTES = 64 << 20


def _normalise(x: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    # An all-zero descriptor has cosine similarity 0 with everything.
    return x / np.where(norm > 0, norm, 1.0)


def _scores(db: np.ndarray, q: np.ndarray, db_sq: np.ndarray | None) -> np.ndarray:
    """Larger is better: cosine similarity, or the negative squared Euclidean distance less the
    query's own squared norm (a per-row constant that does not change the order)."""
    s = q @ db.T
    if db_sq is not None:
        s *= 2.0
        s -= db_sq[None, :]
    return s


def top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Column indices of the k best scores of each row, best first, ties by lower index."""
    n = scores.shape[1]
    if k >= n:
        return np.argsort(-scores, axis=1, kind="stable")
    neg = np.negative(scores)
    cols = np.argpartition(neg, k - 1, axis=1)[:, :k]
    kth = np.take_along_axis(scores, cols, axis=1).min(axis=1)
    # argpartition picks arbitrarily among scores equal to the k-th; redo those rows exactly.
    picked_tied = (np.take_along_axis(scores, cols, axis=1) == kth[:, None]).sum(axis=1)
    all_tied = (scores == kth[:, None]).sum(axis=1)
    for i in np.flatnonzero(all_tied > picked_tied):
        above = np.flatnonzero(scores[i] > kth[i])
        tied = np.flatnonzero(scores[i] == kth[i])[: k - len(above)]
        cols[i] = np.concatenate([above, tied])
    cols.sort(axis=1)
    picked = np.take_along_axis(scores, cols, axis=1)
    order = np.argsort(-picked, axis=1, kind="stable")
    return np.take_along_axis(cols, order, axis=1)


def rank(database: np.ndarray, queries: np.ndarray, similarity: str, k: int,
         progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Indices (len(queries), min(k, len(database))) of the best database rows for each query."""
    if similarity not in SIMILARITIES:
        raise VinebenchError(f"unknown similarity {similarity!r}; use one of {SIMILARITIES}")
    db = np.ascontiguousarray(database, dtype=np.float32)
    q = np.ascontiguousarray(queries, dtype=np.float32)
    if db.ndim != 2 or q.ndim != 2 or db.shape[1] != q.shape[1]:
        raise VinebenchError(f"descriptor shapes do not match: database {db.shape}, queries {q.shape}")
    if not (np.isfinite(db).all() and np.isfinite(q).all()):
        raise VinebenchError("descriptors contain NaN or infinite values: the method is broken for "
                             "these inputs")
    k = min(k, len(db))
    if len(q) == 0 or k == 0:
        return np.zeros((len(q), k), dtype=np.int64)
    db_sq = None
    if similarity == "cosine":
        db, q = _normalise(db), _normalise(q)
    else:
        db_sq = np.einsum("ij,ij->i", db, db)
    rows = max(1, _CHUNK_BYTES // (4 * len(db)))
    out = np.empty((len(q), k), dtype=np.int64)
    for start in range(0, len(q), rows):
        chunk = q[start:start + rows]
        out[start:start + len(chunk)] = top_k(_scores(db, chunk, db_sq), k)
        if progress is not None:
            progress(len(chunk))
    return out
