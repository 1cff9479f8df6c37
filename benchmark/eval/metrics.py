"""Recall@N, Recall@1% and mean reciprocal rank, per evaluation pair and over pairs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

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
    """Metrics of one (database, query set) pair. Recalls are percentages."""

    label: str
    n_database: int
    queries_evaluated: int
    queries_skipped: int
    recall_at: list[float] | None = None
    recall_at_1pct: float | None = None
    mrr: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def pair_metrics(label: str, ranked: np.ndarray, matches: Sequence[np.ndarray],
                 n_database: int) -> PairMetrics:
    """Metrics from ranked database indices (queries, k) and each query's true matches.

    Queries without any true match are not evaluated and only counted. Ranks past the retrieved
    k count as misses; when the database has fewer than 25 scans, Recall@N for N past its size
    equals Recall@|database|. A pair with no evaluated query has no recall (None).
    """
    if len(ranked) != len(matches):
        raise ValueError(f"{len(ranked)} rankings for {len(matches)} queries")
    has_match = np.array([len(m) > 0 for m in matches], dtype=bool)
    evaluated = int(has_match.sum())
    skipped = len(matches) - evaluated
    if evaluated == 0:
        return PairMetrics(label, n_database, 0, skipped)
    k = ranked.shape[1]
    # One membership test for all queries: (query, database index) pairs packed into one key.
    rows = np.flatnonzero(has_match)
    width = int(max(n_database, ranked.max(initial=-1) + 1))
    true_keys = np.concatenate([i * width + np.asarray(matches[i], np.int64) for i in rows])
    hits = np.isin(rows[:, None] * width + ranked[rows], true_keys)
    first_hit = np.where(hits.any(axis=1), hits.argmax(axis=1), np.inf)
    ns = np.arange(1, MAX_N + 1)
    recall = [(first_hit < n).mean() * 100.0 for n in ns]
    top = min(one_percent(n_database), k)
    r1pct = float((first_hit < top).mean() * 100.0)
    within = first_hit < min(MAX_N, k)
    rr = np.where(within, 1.0 / (np.where(within, first_hit, 0) + 1.0), 0.0)
    return PairMetrics(label, n_database, evaluated, skipped, [float(r) for r in recall], r1pct,
                       float(rr.mean()))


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
