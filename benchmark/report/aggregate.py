"""The numbers of one report cell: a whole record, one of its splits, or one descriptor prefix.

Every table, figure and the leaderboard take their numbers from `estimate`, which averages the
per-pair metrics without weights, as the runner does (`vinebench.eval.metrics.summarise`).

The 95 % interval (`ci=True`) is a percentile bootstrap over queries that keeps that aggregation:
each resample draws every pair's evaluated queries again with replacement, within the pair, and
takes the unweighted mean of the pairs' recalls. For a recall, which averages 0/1 hits, the hits
of a pair's resample follow Binomial(n, k / n) (n queries, k hits) exactly, so they are drawn as
such. A query scan searched in several databases (the zone protocols pair every run with every
other) is resampled independently in each pair.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vinebench.eval.metrics import MISS, PairMetrics, from_first_hit, one_percent, summarise

CI_LEVEL = 95.0
CI_RESAMPLES = 2000
CI_SEED = 0
_METRICS = ("r1", "r1pct")


@dataclass(frozen=True)
class Interval:
    lo: float
    hi: float


@dataclass(frozen=True)
class Estimate:
    recall_at: tuple[float, ...]  # Recall@1..25, percent
    r1pct: float
    mrr: float
    queries: int
    pairs: int
    ci: dict[str, Interval] | None = None  # "r1", "r1pct" -> interval, when asked and possible

    @property
    def r1(self) -> float:
        return self.recall_at[0]


def ci_unavailable(record: dict) -> str | None:
    """Why a record cannot give intervals (None when it can)."""
    if record["schema_version"] < 2:
        return "no per-query ranks (schema 1 record): rerun it with --overwrite always"
    return None


def pairs_of(record: dict, split: str | tuple[str, ...] | None = None) -> list[dict]:
    """The pairs of the whole record, of the split labelled `split`, or of the splits labelled
    by any of a tuple of labels."""
    labels = (split,) if isinstance(split, str) else split
    return [pair for s in record["splits"] if labels is None or s["label"] in labels
            for pair in s["pairs"]]


def split_labels(record: dict) -> list[str]:
    return [s["label"] for s in record["splits"]]


def estimate(record: dict, split: str | tuple[str, ...] | None = None, prefix: str | None = None,
             ci: bool = False) -> Estimate | None:
    """The cell's numbers: over the whole record or the split(s) labelled `split`, with the full
    descriptor or its first `prefix` dimensions. None when the cell has no evaluated query, no
    such split, or (for a prefix) no per-pair ranks of it."""
    pairs = pairs_of(record, split)
    if prefix is None:
        metrics = [_metrics_of(p) for p in pairs]
        ranks = [p.get("first_hit") for p in pairs]
    else:
        ranks = [(p.get("prefix_first_hit") or {}).get(prefix) for p in pairs]
        if any(r is None for r in ranks):
            return None
        metrics = [from_first_hit(p["label"], r, p["n_database"], p["queries_skipped"])
                   for p, r in zip(pairs, ranks)]
    summary = summarise(metrics)
    if summary.recall_at is None:
        return None
    intervals = None
    if ci and ci_unavailable(record) is None:
        scored = [(np.asarray(r, np.int64), p["n_database"]) for p, r in zip(pairs, ranks)
                  if len(r) > 0]
        intervals = {name: bootstrap([_hits(r, n, name) for r, n in scored], seed=i)
                     for i, name in enumerate(_METRICS)}
    return Estimate(tuple(summary.recall_at), summary.recall_at_1pct, summary.mrr,
                    summary.queries_evaluated, summary.pairs - summary.pairs_without_matches,
                    intervals)


def _metrics_of(pair: dict) -> PairMetrics:
    return PairMetrics(pair["label"], pair["n_database"], pair["queries_evaluated"],
                       pair["queries_skipped"], pair.get("recall_at"), pair.get("recall_at_1pct"),
                       pair.get("mrr"))


def _hits(first_hit: np.ndarray, n_database: int, metric: str) -> np.ndarray:
    """Each query's 0/1 hit for Recall@1 or Recall@1%."""
    top = 1 if metric == "r1" else one_percent(n_database)
    return (first_hit != MISS) & (first_hit < top)


def bootstrap(hits: Sequence[np.ndarray], seed: int = 0, resamples: int = CI_RESAMPLES,
              level: float = CI_LEVEL) -> Interval:
    """Percentile interval of the unweighted mean over pairs of each pair's hit rate (percent),
    resampling queries with replacement within each pair; seeded by (CI_SEED, seed)."""
    n = np.array([len(h) for h in hits], dtype=np.int64)
    k = np.array([int(np.count_nonzero(h)) for h in hits], dtype=np.int64)
    rng = np.random.default_rng([CI_SEED, seed])
    drawn = rng.binomial(n, k / n, size=(resamples, len(n)))
    means = (drawn / n).mean(axis=1) * 100.0
    tail = (100.0 - level) / 2
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return Interval(float(lo), float(hi))
