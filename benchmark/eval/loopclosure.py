"""Loop-closure scores of the top-1 retrievals: the precision-recall curve over a threshold on the
top-1 descriptor distance, F1max, its area, Recall at 100 % precision, and a threshold carried
from the training month's own cell to the others (`transfer`).

The convention (Scan Context, Kim and Kim 2018; OverlapTransformer, Ma et al. 2022) is
METRICS_DOC: every query of a pair takes part, also one without a true match.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

METRICS_DOC = {
    "loop_closure": (
        "As in the Scan Context and OverlapTransformer evaluations: every query of every pair (also "
        "those without a database scan within the positive radius) is a loop-closure candidate, its top-1 database scan the proposed match, scored by the "
        "top-1 descriptor distance (Euclidean, or 1 - cosine similarity for cosine methods; for a "
        "re-ranking method the distance of its similarity on the plain descriptors). A query is a "
        "positive when a database scan lies within the positive radius. At threshold t a query is "
        "accepted when its distance is <= t; an accepted query is a true positive when its top-1 "
        "scan lies within the positive radius, else a false positive. Precision = TP / accepted, "
        "recall = TP / positives. The sweep takes every observed top-1 distance as t. f1max is "
        "the largest F1 over the sweep and threshold its t (the smallest such); pr_auc the area "
        "under the precision-recall curve as a step function (sum over thresholds of the recall "
        "gained times the precision there); recall_at_100_precision the largest recall at a "
        "threshold accepting no false positive (0 when the smallest top-1 distance is a false "
        "positive's). Over a record "
        "the queries of all its pairs are pooled."),
    "transfer": (
        "On seasonal and run2-held-out protocols: the threshold maximising F1 on the training "
        "month's own cell (seasonal: the split X->X; run2: the split of the training campaign) is "
        "frozen and applied to every other cell trained on it, which reports its precision, "
        "recall and F1 at that threshold."),
    "top1_outcomes": (
        "Of the evaluated queries (those with a database scan within the positive radius), the "
        "share whose top-1 scan is: correct (within the radius and, for a query in an inter-row, in "
        "its inter-row), adjacent_row (within the radius, in another inter-row or off the rows), "
        "same_row_far (in the query's inter-row, beyond the radius), far (anything else); "
        "percent, as the mean over pairs, so correct = row_recall_at[0] and correct + "
        "adjacent_row = recall_at[0]. Headland and unknown-row queries use the radius alone."),
    "strata": (
        "Queries pooled over the pairs. direction: the heading of the database scan nearest to "
        "the query against the query's, same within 45 degrees, reverse within 45 degrees of "
        "opposite (crossing queries are in neither); place: the query's row label (unknown in "
        "neither); campaign: the nearest database scan's campaign against the query's; month_gap: "
        "the months between them."),
    "row_recall_at": (
        "Recall@1..25 where a retrieved scan counts only when it lies within the positive radius "
        "and, for a query in an inter-row, in the query's inter-row; headland and unknown-row "
        "queries count by the radius alone (row_queries gives how many of each were evaluated)."),
    "radius_sweep": (
        "Recall@1 and row-aware Recall@1 with the positive radius set to each value, from the same "
        "top-1: a query is evaluated when a database scan lies within that radius."),
}
CURVE_POINTS = 256   # the curve the sidecar keeps: thinned to about this many points


@dataclass(frozen=True)
class Candidates:
    """The loop-closure candidates of some pairs: per query its top-1 distance, whether that top-1
    lies within the radius, and whether the query has a true match."""

    distance: np.ndarray
    correct: np.ndarray
    positive: np.ndarray

    @classmethod
    def of(cls, details: Sequence[dict]) -> "Candidates":
        cat = lambda key: np.concatenate([np.asarray(d[key]) for d in details] or [np.zeros(0)])
        cls_codes = cat("top1_class").astype(np.int64)
        return cls(cat("top1_distance").astype(np.float64), np.isin(cls_codes, (0, 1)),
                   cat("positive").astype(bool))


def sweep(c: Candidates) -> dict[str, np.ndarray]:
    """Threshold, precision, recall and F1 at every distinct observed top-1 distance."""
    order = np.argsort(c.distance, kind="stable")
    d = c.distance[order]
    tp = np.cumsum(c.correct[order])
    fp = np.cumsum(~c.correct[order])
    last = np.r_[d[1:] != d[:-1], True] if len(d) else np.zeros(0, bool)
    d, tp, fp = d[last], tp[last], fp[last]
    positives = int(c.positive.sum())
    precision = tp / np.maximum(tp + fp, 1)
    recall = tp / positives if positives else np.zeros(len(tp))
    f1 = np.where(precision + recall > 0, 2 * precision * recall /
                  np.where(precision + recall > 0, precision + recall, 1), 0.0)
    return {"threshold": d, "precision": precision, "recall": recall, "f1": f1, "fp": fp}


def scores(c: Candidates) -> dict | None:
    """f1max, threshold, pr_auc, recall_at_100_precision and the counts (None without queries)."""
    if len(c.distance) == 0:
        return None
    s = sweep(c)
    best = int(np.argmax(s["f1"]))
    gained = np.diff(np.r_[0.0, s["recall"]])
    clean = s["fp"] == 0
    return {"f1max": float(s["f1"][best]), "threshold": float(s["threshold"][best]),
            "pr_auc": float(np.sum(gained * s["precision"])),
            "recall_at_100_precision": float(s["recall"][clean].max()) if clean.any() else 0.0,
            "queries": int(len(c.distance)), "positives": int(c.positive.sum())}


def at_threshold(c: Candidates, threshold: float) -> dict:
    """Precision, recall and F1 of accepting the queries whose top-1 distance is <= threshold."""
    accepted = c.distance <= threshold
    tp = int(np.sum(accepted & c.correct))
    n_acc, positives = int(accepted.sum()), int(c.positive.sum())
    precision = tp / n_acc if n_acc else None
    recall = tp / positives if positives else None
    f1 = (2 * precision * recall / (precision + recall)
          if precision and recall else 0.0 if precision is not None and recall is not None else None)
    return {"precision": precision, "recall": recall, "f1": f1, "accepted": n_acc,
            "positives": positives, "queries": int(len(c.distance))}


def curve(c: Candidates) -> dict:
    """The precision-recall curve thinned to about CURVE_POINTS points, the F1max point kept."""
    s = sweep(c)
    n = len(s["threshold"])
    if n == 0:
        return {"threshold": [], "precision": [], "recall": []}
    keep = np.unique(np.r_[np.linspace(0, n - 1, min(n, CURVE_POINTS)).round().astype(int),
                           int(np.argmax(s["f1"]))])
    return {k: [float(v) for v in s[k][keep]] for k in ("threshold", "precision", "recall")}


def transfer(kind: str, config: dict, split_labels: Sequence[str],
             per_split: Sequence[Candidates]) -> dict | None:
    """The transferred operating points of a seasonal or run2-held-out protocol (None for others)."""
    by_label = dict(zip(split_labels, per_split))
    sources: dict[str, list[str]] = {}
    if kind == "seasonal":
        for label in split_labels:
            train, _, test = label.partition("->")
            if test != train:
                sources.setdefault(f"{train}->{train}", []).append(label)
    elif kind == "run_held_out":
        own = str(config.get("train_campaign"))
        sources[own] = [label for label in split_labels if label != own]
    else:
        return None
    out = []
    for source, targets in sources.items():
        if source not in by_label:
            continue
        own = scores(by_label[source])
        if own is None:
            continue
        out.append({"source": source, "threshold": own["threshold"], "f1max": own["f1max"],
                    "cells": {t: at_threshold(by_label[t], own["threshold"]) for t in targets}})
    return {"operating_points": out}
