"""Scoring a protocol's cells: every (database, query set) pair of every split, at every
descriptor size the method offers, into the metrics a result record keeps."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vinebench.eval.groundtruth import leakage, true_matches
from vinebench.eval.metrics import PairMetrics, Summary, needed_k, pair_metrics, summarise
from vinebench.eval.outcomes import QueryContext, pair_outcomes
from vinebench.eval.vineyard import VineyardScores, score_vineyard
from vinebench.progress import progress_bar

if TYPE_CHECKING:
    import pandas as pd

    from vinebench.protocols.base import Split

# (database descriptors, query descriptors, k) -> (queries, k) database indices, best first
Ranker = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


@dataclass(frozen=True)
class Descriptors:
    """Descriptors of some rows of a protocol's scan table."""

    rows: np.ndarray      # sorted table rows
    vectors: np.ndarray   # (len(rows), dim) float32, in the order of `rows`

    def of(self, rows: np.ndarray) -> np.ndarray:
        return self.vectors[np.searchsorted(self.rows, rows)]


@dataclass(frozen=True)
class Evaluation:
    """The metrics of a whole protocol: over all pairs, per split, and per descriptor prefix."""

    summary: Summary
    splits: list[dict]
    prefixes: dict[str, dict]
    vineyard: VineyardScores | None = None


def needed_rows(splits: Sequence[Split]) -> np.ndarray:
    """The sorted table rows that some pair searches or queries."""
    return np.unique(np.concatenate([np.r_[p.database, p.queries] for s in splits for p in s.pairs]))


def evaluate(table: pd.DataFrame, splits: Sequence[Split],
             descriptors: Descriptors | Sequence[Descriptors], ranker: Ranker, dim: int,
             nested_dims: Sequence[int] = (), quiet: bool = False,
             context: QueryContext | None = None, similarity: str = "euclidean") -> Evaluation:
    """Rank and score every pair, with `descriptors` or, given one per split, with the split's
    own (a learned method trained for each cell); with the full descriptor, and with the first d dimensions for
    each Matryoshka size d in `nested_dims` (whose last is the full size). Each pair keeps the
    first-hit rank of every evaluated query (`first_hit`), and of every prefix
    (`prefix_first_hit`, by size) when the method has them. With the scans' `context` (row
    labels), the full descriptor's ranking is also scored as vinebench.eval.vineyard says, and
    each pair keeps its top-1 detail."""
    xy = table[["easting", "northing"]].to_numpy(np.float64)
    dims = list(nested_dims) or [int(dim)]
    full = dims[-1]
    per_dim: dict[int, list[PairMetrics]] = {d: [] for d in dims}
    details: list[list[dict]] = []
    split_docs = []
    per_split = ([descriptors] * len(splits) if isinstance(descriptors, Descriptors)
                 else list(descriptors))
    if len(per_split) != len(splits):
        raise ValueError(f"{len(per_split)} descriptor sets for {len(splits)} splits")
    with progress_bar(sum(len(s.pairs) for s in splits), "evaluating", quiet, unit="pair") as advance:
        for split, descriptors_of_split in zip(splits, per_split):
            own_details: list[dict] = []
            for pair in split.pairs:
                matches = true_matches(xy[pair.database], xy[pair.queries], split.positive_radius)
                k = needed_k(len(pair.database))
                db = descriptors_of_split.of(pair.database)
                q = descriptors_of_split.of(pair.queries)
                for d in dims:
                    ranked = ranker(db[:, :d], q[:, :d], k)
                    per_dim[d].append(pair_metrics(pair.label, ranked, matches, len(pair.database)))
                if context is not None:   # `ranked` is the full descriptor's (dims ends with it)
                    own_details.append(pair_outcomes(
                        context, pair.database, pair.queries, ranked, matches,
                        per_dim[full][-1].first_hit, db, q, similarity, split.positive_radius))
                advance(1)
            first = len(per_dim[full]) - len(split.pairs)
            own = per_dim[full][first:]
            pairs = [p.to_dict() for p in own]
            if nested_dims:
                for i, pair in enumerate(pairs):
                    pair["prefix_first_hit"] = {str(d): per_dim[d][first + i].first_hit for d in dims}
            details.append(own_details)
            split_docs.append({"label": split.label, "train": int(len(split.train)),
                               "leakage": leakage(table, split),
                               "positive_radius": split.positive_radius,
                               "tuple_radii": list(split.tuple_radii), **vars(summarise(own)),
                               "pairs": pairs})
    prefixes = {}
    if nested_dims:
        for d in dims:
            s = summarise(per_dim[d])
            prefixes[str(d)] = {"recall_at": s.recall_at, "recall_at_1pct": s.recall_at_1pct,
                                "mrr": s.mrr}
    vineyard = score_vineyard(split_docs, details) if context is not None else None
    return Evaluation(summarise(per_dim[full]), split_docs, prefixes, vineyard)
