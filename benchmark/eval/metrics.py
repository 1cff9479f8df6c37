"""Recall@N, Recall@1% and mean reciprocal rank, per evaluation pair and over pairs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np

MAX_N = 25


def one_percent(n_database: int) -> int:
    """How many retrieved scans Recall@1% looks at: max(round(|database| / 100), 1).

    Python's round() (half to even), as in the PointNetVLAD evaluation.
    """
    return max(int(round(n_database / 100.0)), 1)


def needed_k(n_database: int) -> int:
    """How many ranked database scans the metrics need."""
    return min(n_database, max(MAX_N, one_percent(n_database)))


@dataclass
class PairMetrics:
    """Metrics of one (database, query set) pair. Recalls are percentages.

    `first_hit` holds, for each evaluated query in query order, the 0-based rank of its first true
    match among the retrieved database scans, or MISS when none was retrieved: every metric of the
    pair is a function of it and `n_database` (see `from_first_hit`).
    """

    label: str
    n_database: int
    queries_evaluated: int
    queries_skipped: int
    recall_at: list[float] | None = None
    recall_at_1pct: float | None = None
    mrr: float | None = None
    first_hit: list[int] = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("recall_at", "first_hit"):
            if out[key] is not None:
                out[key] = list(out[key])
        return out


MISS = -1  # first_hit of a query whose true matches were all ranked past the retrieved k


def pair_metrics(label: str, ranked: np.ndarray, matches: Sequence[np.ndarray],
                 n_database: int) -> PairMetrics:
    """Metrics from ranked database indices (queries, k) and each query's true matches.

    Queries without any true match are not evaluated and only counted. Ranks past the retrieved
    k count as misses; when the database has fewer than 25 scans, Recall@N for N past its size
    equals Recall@|database|. A pair with no evaluated query has no recall (None).
    """
    if len(ranked) != len(matches):
        raise ValueError(f"{len(ranked)} rankings for {len(matches)} queries")
    rows = np.flatnonzero([len(m) > 0 for m in matches])
    skipped = len(matches) - len(rows)
    if len(rows) == 0:
        return from_first_hit(label, np.empty(0, np.int64), n_database, skipped)
    hits = ranked_matches(ranked, matches, n_database)[rows]
    first_hit = np.where(hits.any(axis=1), hits.argmax(axis=1), MISS)
    return from_first_hit(label, first_hit, n_database, skipped)


def ranked_matches(ranked: np.ndarray, matches: Sequence[np.ndarray], n_database: int) -> np.ndarray:
    """(queries, k) booleans: whether each ranked database index is among its query's true matches.

    One sorted search for all queries: each (query, database index) pair packed into one key.
    """
    ranked = np.asarray(ranked, np.int64)
    lengths = np.fromiter((len(m) for m in matches), np.int64, len(matches))
    if lengths.sum() == 0:
        return np.zeros(ranked.shape, bool)
    flat = np.concatenate([np.asarray(m, np.int64) for m in matches if len(m)])
    width = int(max(n_database, ranked.max(initial=-1) + 1, flat.max() + 1))
    keys = np.repeat(np.arange(len(matches), dtype=np.int64) * width, lengths) + flat
    keys.sort()  # already sorted when each query's matches are
    probe = np.arange(len(ranked), dtype=np.int64)[:, None] * width + ranked
    return keys[np.minimum(np.searchsorted(keys, probe), len(keys) - 1)] == probe


def from_first_hit(label: str, first_hit: np.ndarray | Sequence[int], n_database: int,
                   queries_skipped: int) -> PairMetrics:
    """A pair's metrics from the first-hit rank of each evaluated query (MISS: not retrieved).

    A rank is always below the number retrieved, k = needed_k(n_database), so Recall@N and
    Recall@1% need no k: a hit within min(N, k) is a hit within N.
    """
    first_hit = np.asarray(first_hit, dtype=np.int64)
    evaluated = len(first_hit)
    if evaluated == 0:
        return PairMetrics(label, n_database, 0, queries_skipped)
    ranks = np.where(first_hit == MISS, np.inf, first_hit)
    recall = (ranks[:, None] < np.arange(1, MAX_N + 1)).mean(axis=0) * 100.0
    r1pct = float((ranks < one_percent(n_database)).mean() * 100.0)
    within = ranks < MAX_N
    rr = np.where(within, 1.0 / (np.where(within, ranks, 0) + 1.0), 0.0)
    return PairMetrics(label, n_database, evaluated, queries_skipped, recall.tolist(),
                       r1pct, float(rr.mean()), first_hit.tolist())


@dataclass
class Summary:
    """Unweighted means over the pairs that evaluated at least one query."""

    recall_at: list[float] | None
    recall_at_1pct: float | None
    mrr: float | None
    queries_evaluated: int
    queries_skipped: int
    pairs: int
    pairs_without_matches: int


def summarise(pairs: Sequence[PairMetrics]) -> Summary:
    scored = [p for p in pairs if p.queries_evaluated > 0]
    evaluated = sum(p.queries_evaluated for p in pairs)
    skipped = sum(p.queries_skipped for p in pairs)
    if not scored:
        return Summary(None, None, None, evaluated, skipped, len(pairs), len(pairs))
    recall = np.mean([p.recall_at for p in scored], axis=0)
    return Summary([float(r) for r in recall],
                   float(np.mean([p.recall_at_1pct for p in scored])),
                   float(np.mean([p.mrr for p in scored])),
                   evaluated, skipped, len(pairs), len(pairs) - len(scored))
