"""The validation slice of a training: training scans held out to draw the training curve.

`hold_out(data, n)` takes n scans spread evenly over the training set in its order (runs one after
another, each in time order): item floor((j + 1/2) * len / n) for j = 0 .. n-1. They never train;
test queries are never among them, since they come from the training split alone. `recall` scores
the network on the slice as a benchmark cell scores a protocol: each run's held-out scans query the
held-out scans of the other runs, a true match lies within the split's positive radius, and
Recall@1 and Recall@1% are averaged over those (database, query set) pairs without weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.errors import VinebenchError
from vinebench.eval.groundtruth import true_matches
from vinebench.eval.metrics import needed_k, pair_metrics, summarise
from vinebench.eval.ranking import rank
from vinebench.train.tuples import TrainingSet

RULE = ("n training scans spread evenly over the training set in table order (item "
        "floor((j + 1/2) * scans / n), j = 0 .. n-1), held out of training; each run's held-out "
        "scans query those of the other runs, matches within the positive radius")


class ValidationError(VinebenchError):
    """A validation slice that the training set cannot give."""


@dataclass(frozen=True, eq=False)
class ValidationSlice:
    items: np.ndarray   # indices into the full training set
    xy: np.ndarray
    runs: np.ndarray
    radius: float

    def describe(self, queries: int | None = None) -> dict:
        out = {"scans": int(len(self.items)), "rule": RULE, "positive_radius": self.radius,
               "runs": len(set(self.runs.tolist()))}
        if queries is not None:
            out["queries_evaluated"] = queries
        return out


def slice_items(size: int, n: int) -> np.ndarray:
    """The items held out of a training set of `size` scans: n of them, evenly spread."""
    return np.floor((np.arange(n) + 0.5) * size / n).astype(np.int64)


def hold_out(data: TrainingSet, n: int) -> tuple[TrainingSet, ValidationSlice]:
    """(the training set without the slice, the slice) of `data`, n scans held out."""
    if data.runs is None:
        raise ValidationError(f"training set {data.label!r} names no runs: a validation slice "
                              "needs each scan's run")
    if n > len(data) // 2:
        raise ValidationError(f"--validation {n}: the training set of {data.label!r} has "
                              f"{len(data)} scans; hold out at most half ({len(data) // 2})")
    held = slice_items(len(data), n)
    if len(set(data.runs[held].tolist())) < 2:
        raise ValidationError(f"--validation {n}: the held-out scans of {data.label!r} come from "
                              "one run, so no query has a database: hold out more scans")
    keep = np.setdiff1d(np.arange(len(data)), held)
    rest = data.subset(keep)
    if not any(len(p) for p in rest.positives):
        raise ValidationError(f"--validation {n}: without the slice, no training scan of "
                              f"{data.label!r} has a positive left: hold out fewer scans")
    return rest, ValidationSlice(held, data.xy[held], data.runs[held], data.positive_radius)


@dataclass(frozen=True)
class ValidationScore:
    recall_at_1: float | None
    recall_at_1pct: float | None
    queries: int


def recall(vs: ValidationSlice, descriptors: np.ndarray, similarity: str) -> ValidationScore:
    """Recall@1 and Recall@1% (percent) of the slice's descriptors, in slice order."""
    pairs = []
    for run in sorted(set(vs.runs.tolist())):
        queries = np.flatnonzero(vs.runs == run)
        database = np.flatnonzero(vs.runs != run)
        ranked = rank(descriptors[database], descriptors[queries], similarity,
                      needed_k(len(database)))
        matches = true_matches(vs.xy[database], vs.xy[queries], vs.radius)
        pairs.append(pair_metrics(run, ranked, matches, len(database)))
    s = summarise(pairs)
    return ValidationScore(s.recall_at[0] if s.recall_at else None, s.recall_at_1pct,
                           s.queries_evaluated)
