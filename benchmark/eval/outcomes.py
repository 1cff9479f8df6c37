"""Vineyard-aware scores of one retrieval: the top-1 outcome of every query, row-aware recall, the
positive-radius sweep, MRR over found queries and the strata, from the ranking the recalls use
(no second search) and the trajectory's row labels (vinebench.data.rows).

Per pair (`pair_outcomes`) every query keeps its top-1 database index, that scan's descriptor
distance (Euclidean, or 1 - cosine similarity), its class and whether it has a true match; the
record's numbers are means over pairs, as the recalls are (`summarise_outcomes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from vinebench.data.rows import HEADLAND, IN_ROW, UNKNOWN, RowLabels
from vinebench.eval.metrics import MAX_N, MISS, one_percent, ranked_matches
from vinebench.top1_file import as_reported

CLASSES = ("correct", "adjacent_row", "same_row_far", "far")
CORRECT, ADJACENT_ROW, SAME_ROW_FAR, FAR = range(4)
RADII = (1.0, 2.0, 3.0, 5.0, 7.5, 10.0)
SAME_DIRECTION_DEG = 45.0
MRR_CONVENTION = ("mrr: per pair, the mean over its evaluated queries of 1 / (rank of the first true "
                  f"match), a query whose first true match lies past the top {MAX_N} counting 0, "
                  "averaged over pairs as the recalls are; mrr_found: the same over only the "
                  f"queries whose first true match lies within the top {MAX_N} (as Wild-Places "
                  "reports it), averaged over the pairs that have such a query")


@dataclass(frozen=True)
class QueryContext:
    """What the scores need to know about scans beyond their descriptors (per table row)."""

    xy: np.ndarray          # (rows, 2) float64 easting, northing
    rows: RowLabels         # aligned with the table
    campaign: np.ndarray    # str
    month: np.ndarray       # int
    _trees: dict = field(default_factory=dict, repr=False, compare=False)

    def nearest(self, database: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(metres, database position) of each query's nearest database scan; one search tree per
        database (pairs share their databases)."""
        held = self._trees.get("database")
        if held is not database:
            origin = self.xy[database].mean(axis=0)
            self._trees.update(database=database, origin=origin,
                               tree=cKDTree(self.xy[database] - origin))
        origin, tree = self._trees["origin"], self._trees["tree"]
        dist, nn = tree.query(self.xy[queries] - origin, k=1)
        return np.asarray(dist, np.float64), np.asarray(nn, np.int64)


def descriptor_distance(db: np.ndarray, q: np.ndarray, top1: np.ndarray, similarity: str
                        ) -> np.ndarray:
    """Distance of each query to its top-1 database descriptor: Euclidean, or 1 - cosine, in
    float32 precision: the shortest decimal that reads back as the same float32 (what the sidecar
    holds, in about half the digits of a float64, so the scores recompute from it)."""
    a = np.asarray(q, np.float64)
    b = np.asarray(db)[top1].astype(np.float64)
    if similarity == "cosine":
        na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        cos = np.einsum("ij,ij->i", a, b) / np.where(na * nb > 0, na * nb, 1.0)
        d = 1.0 - np.where(na * nb > 0, cos, 0.0)
    else:
        d = np.linalg.norm(a - b, axis=1)
    return as_reported(d)


def pair_outcomes(ctx: QueryContext, database: np.ndarray, queries: np.ndarray,
                  ranked: np.ndarray, matches: Sequence[np.ndarray], first_hit: Sequence[int],
                  db_desc: np.ndarray, q_desc: np.ndarray, similarity: str, radius: float) -> dict:
    """One pair's per-query detail (all queries, in query order; `row_first_hit` and the strata
    codes for the evaluated ones, in their order)."""
    n = len(queries)
    positive = np.array([len(m) > 0 for m in matches], bool)
    if ranked.shape[1] == 0:
        top1 = np.zeros(n, np.int64)
    else:
        top1 = ranked[:, 0].astype(np.int64)
    dist = descriptor_distance(db_desc, q_desc, top1, similarity)
    rows = ctx.rows
    q_row = rows.inter_row[queries]
    q_in_row = rows.place[queries] == IN_ROW
    metres = np.hypot(*(ctx.xy[database][top1] - ctx.xy[queries]).T)
    # the top-1 lies within the radius exactly when the first true match is at rank 0
    within = np.zeros(n, bool)
    within[positive] = np.asarray(first_hit, np.int64) == 0
    same_row = q_in_row & (rows.inter_row[database][top1] == q_row)
    row_ok = np.where(q_in_row, same_row, True)
    cls = np.where(within, np.where(row_ok, CORRECT, ADJACENT_ROW),
                   np.where(same_row, SAME_ROW_FAR, FAR)).astype(np.int64)
    evaluated = np.flatnonzero(positive)
    row_hit = _row_first_hit(ranked[evaluated], [matches[i] for i in evaluated],
                             rows.inter_row[database], q_row[evaluated], q_in_row[evaluated])
    # the nearest database scan of each query: its heading, campaign and month
    nn_dist, nn = ctx.nearest(database, queries)
    dbn = database[nn]
    turn = np.abs((rows.heading[queries] - rows.heading[dbn] + 180.0) % 360.0 - 180.0)
    direction = np.where(turn <= SAME_DIRECTION_DEG, 0,
                         np.where(turn >= 180.0 - SAME_DIRECTION_DEG, 1, -1))
    return {"top1": top1.tolist(), "top1_distance": dist.tolist(), "top1_class": cls.tolist(),
            "positive": positive.astype(int).tolist(), "row_first_hit": row_hit.tolist(),
            "_metres": metres, "_nn_metres": nn_dist, "_same_row": same_row, "_in_row": q_in_row,
            "_place": rows.place[queries], "_direction": direction,
            "_same_campaign": ctx.campaign[dbn] == ctx.campaign[queries],
            "_month_gap": np.abs(ctx.month[dbn] - ctx.month[queries]),
            "_first_hit": np.asarray(first_hit, np.int64), "_n_database": len(database),
            "_radius": radius}


def _row_first_hit(ranked: np.ndarray, matches: Sequence[np.ndarray], db_row: np.ndarray,
                   q_row: np.ndarray, q_in_row: np.ndarray) -> np.ndarray:
    """Rank of the first true match that is also in the query's inter-row (headland and unknown
    queries: the first true match), MISS when none was retrieved."""
    if len(ranked) == 0:
        return np.zeros(0, np.int64)
    hits = ranked_matches(ranked, matches, 0)
    hits &= np.where(q_in_row[:, None], db_row[ranked] == q_row[:, None], True)
    return np.where(hits.any(axis=1), hits.argmax(axis=1), MISS).astype(np.int64)


def public(detail: dict) -> dict:
    """What the sidecar keeps of a pair's detail."""
    return {k: v for k, v in detail.items() if not k.startswith("_")}


def _recall_curve(first_hit: np.ndarray) -> np.ndarray:
    ranks = np.where(first_hit == MISS, np.inf, first_hit)
    return (ranks[:, None] < np.arange(1, MAX_N + 1)).mean(axis=0) * 100.0


def _mean(values: list) -> float | None:
    return float(np.mean(values)) if values else None


def summarise_outcomes(details: Sequence[dict]) -> dict:
    """top1_outcomes, row_recall_at, row_queries, radius_sweep, mrr_found and strata over pairs."""
    shares, row_curves, mrr_found = [], [], []
    radii = np.asarray(RADII)
    sweep_hit, sweep_row, sweep_has = [], [], []
    pooled: dict[str, list[np.ndarray]] = {k: [] for k in (
        "r1", "r1pct", "row1", "place", "direction", "same_campaign", "month_gap")}
    for d in details:
        pos = np.asarray(d["positive"], bool)
        cls = np.asarray(d["top1_class"])[pos]
        fh = d["_first_hit"]
        rfh = np.asarray(d["row_first_hit"], np.int64)
        if len(cls):
            shares.append(np.bincount(cls, minlength=len(CLASSES)) * (100.0 / len(cls)))
            row_curves.append(_recall_curve(rfh))
            found = fh[(fh != MISS) & (fh < MAX_N)]
            if len(found):
                mrr_found.append(float(np.mean(1.0 / (found + 1.0))))
        evaluated = d["_nn_metres"][None, :] <= radii[:, None]
        hit = (d["_metres"][None, :] <= radii[:, None]) & evaluated
        row = hit & np.where(d["_in_row"], d["_same_row"], True)[None, :]
        n = evaluated.sum(axis=1)
        sweep_has.append(n > 0)
        sweep_hit.append(100.0 * hit.sum(axis=1) / np.maximum(n, 1))
        sweep_row.append(100.0 * row.sum(axis=1) / np.maximum(n, 1))
        pooled["r1"].append(fh == 0)
        pooled["r1pct"].append((fh != MISS) & (fh < one_percent(d["_n_database"])))
        pooled["row1"].append(rfh == 0)
        for key, name in (("place", "_place"), ("direction", "_direction"),
                          ("same_campaign", "_same_campaign"), ("month_gap", "_month_gap")):
            pooled[key].append(d[name][pos])
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in pooled.items()}
    place = cat["place"]
    sweep = {}
    if details:
        has, hit_m, row_m = np.array(sweep_has), np.array(sweep_hit), np.array(sweep_row)
    for j, r in enumerate(RADII):
        ok = has[:, j] if details else np.zeros(0, bool)
        sweep[f"{r:g}"] = {"recall_at_1": float(hit_m[ok, j].mean()) if ok.any() else None,
                           "row_recall_at_1": float(row_m[ok, j].mean()) if ok.any() else None}
    return {"top1_outcomes": ({c: float(v) for c, v in zip(CLASSES, np.mean(shares, axis=0))}
                              if shares else None),
            "row_recall_at": ([float(v) for v in np.mean(row_curves, axis=0)] if row_curves
                              else None),
            "row_queries": {"in_row": int(np.sum(place == IN_ROW)),
                            "headland": int(np.sum(place == HEADLAND)),
                            "unknown": int(np.sum(place == UNKNOWN))},
            "radius_sweep": sweep,
            "mrr_found": _mean(mrr_found), "mrr_convention": MRR_CONVENTION,
            "strata": _strata(cat)}


def _strata(cat: dict[str, np.ndarray]) -> dict:
    """Recall@1, Recall@1% and row-aware Recall@1 of the pooled evaluated queries of each stratum."""
    place, direction, same = cat["place"], cat["direction"], cat["same_campaign"].astype(bool)
    groups = {"direction": {"same": direction == 0, "reverse": direction == 1},
              "place": {"in_row": place == IN_ROW, "headland": place == HEADLAND},
              "campaign": {"same": same, "cross": ~same}}
    gaps = cat["month_gap"].astype(np.int64)
    groups["month_gap"] = {str(int(g)): gaps == g for g in np.unique(gaps)}
    out: dict[str, dict] = {}
    for name, members in groups.items():
        out[name] = {}
        for key, sel in members.items():
            n = int(sel.sum())
            out[name][key] = {"recall_at_1": 100.0 * float(cat["r1"][sel].mean()) if n else None,
                              "recall_at_1pct": 100.0 * float(cat["r1pct"][sel].mean()) if n else None,
                              "row_recall_at_1": 100.0 * float(cat["row1"][sel].mean()) if n else None,
                              "queries": n}
    return out
