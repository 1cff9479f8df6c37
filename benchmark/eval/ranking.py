"""Exact nearest-neighbour ranking of queries against a database, in bounded memory.

Ties are broken by database index, so a ranking is a pure function of the descriptors. The
score products run on one BLAS thread: an evaluation is thousands of small products, where a
second thread costs far more than it gives (and more still on a busy machine), and the scores'
last bits then do not depend on how many cores the machine has.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np

from vinebench.errors import VinebenchError

SIMILARITIES = ("euclidean", "cosine")
_CHUNK_BYTES = 64 << 20


def _unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length, in float64; an all-zero row stays zero (its cosine similarity
    is 0 with everything)."""
    x = np.asarray(x, dtype=np.float64)
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.where(norm > 0, norm, 1.0)


def _centred(x: np.ndarray, origin: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64) - origin, dtype=np.float32)


@cache
def _blas():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _scores(db: np.ndarray, q: np.ndarray, db_bias: np.ndarray) -> np.ndarray:
    """Larger is better: 2 q.d - bias(d), for centred float32 rows (see `rank`)."""
    s = q @ db.T
    s *= 2.0
    s -= db_bias[None, :]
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
    """Indices (len(queries), min(k, len(database))) of the best database rows for each query.

    Scores are float32 matrix products of rows prepared (normalised, centred) in float64.
    """
    if similarity not in SIMILARITIES:
        raise VinebenchError(f"unknown similarity {similarity!r}; use one of {SIMILARITIES}")
    db, q = np.asarray(database), np.asarray(queries)
    if db.ndim != 2 or q.ndim != 2 or db.shape[1] != q.shape[1]:
        raise VinebenchError(f"descriptor shapes do not match: database {db.shape}, queries {q.shape}")
    if not (np.isfinite(db).all() and np.isfinite(q).all()):
        raise VinebenchError("descriptors contain NaN or infinite values: the method is broken for "
                             "these inputs")
    k = min(k, len(db))
    if len(q) == 0 or k == 0:
        return np.zeros((len(q), k), dtype=np.int64)
    # Both similarities become 2 q.d - bias(d) of rows centred on the database mean: the squared
    # Euclidean distance less a per-query constant. Centring changes no distance, and keeps a
    # component common to all descriptors from cancelling their differences in float32. For
    # cosine the rows are unit vectors u (or zero), and 2 cos = |u_q|^2 + |u_d|^2 - |u_q - u_d|^2:
    # a zero row's bias is one more than the others'.
    if similarity == "cosine":
        db64, prepare_rows = _unit_rows(db), _unit_rows
        zero = (np.linalg.norm(db64, axis=1) == 0).astype(np.float64)
    else:
        db64, prepare_rows = np.asarray(db, dtype=np.float64), np.asarray
        zero = 0.0
    origin = db64.mean(axis=0)
    db = _centred(db64, origin)
    bias = (np.einsum("ij,ij->i", db, db, dtype=np.float64) + zero).astype(np.float32)
    rows = max(1, _CHUNK_BYTES // (4 * len(db)))
    out = np.empty((len(q), k), dtype=np.int64)
    with _blas().limit(limits=1, user_api="blas"):
        for start in range(0, len(q), rows):
            chunk = _centred(prepare_rows(q[start:start + rows]), origin)
            out[start:start + len(chunk)] = top_k(_scores(db, chunk, bias), k)
            if progress is not None:
                progress(len(chunk))
    return out
