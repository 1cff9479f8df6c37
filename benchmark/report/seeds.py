"""The seed spread: cells with records of several training seeds, and which method differences
are differences.

Records of one cell are grouped when they differ in the training seed alone (same method spec,
protocol, dataset fingerprint and training plan but its seed). A group shows the mean, minimum and
maximum of Recall@1 and Recall@1% over its seeds. Two methods on one protocol are compared by their
means; the gap is called a difference only when it is larger than the seed range (max - min) of
either method and than the sum of the two methods' 95 % query-bootstrap half-widths (the mean of
each method's records' half-widths), so that neither another seed nor other queries would be
expected to close it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.hashing import config_hash
from vinebench.report.aggregate import estimate
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.table import Column, Table

METRICS = (("r1", "R@1"), ("r1pct", "R@1%"))


@dataclass(frozen=True)
class SeedGroup:
    spec: str
    protocol: str
    seeds: tuple[int, ...]
    values: dict[str, np.ndarray]      # metric -> one value per seed
    half_width: dict[str, float]       # metric -> mean 95 % bootstrap half-width over the records
    refs: tuple[str, ...]

    def spread(self, metric: str) -> float:
        v = self.values[metric]
        return float(v.max() - v.min())

    def mean(self, metric: str) -> float:
        return float(self.values[metric].mean())


def _plan_without_seed(record: dict) -> str:
    plan = dict((record.get("training") or {}).get("plan") or {})
    plan.pop("seed", None)
    return config_hash(plan)


def seed_groups(inputs: Inputs) -> list[SeedGroup]:
    """The groups of records of one cell that differ in their training seed alone (two or more
    seeds), in report order."""
    grouped: dict[tuple, list[Entry]] = {}
    for entry in inputs.entries:
        training = entry.record.get("training")
        if not training or training.get("seed") is None:
            continue
        key = (entry.spec, entry.protocol, entry.record["dataset"]["fingerprint"],
               _plan_without_seed(entry.record))
        grouped.setdefault(key, []).append(entry)
    out = []
    for (spec, protocol, _, _), entries in grouped.items():
        by_seed = {e.record["training"]["seed"]: e for e in entries}  # one record a seed
        if len(by_seed) < 2:
            continue
        seeds = tuple(sorted(by_seed))
        estimates = [estimate(by_seed[s].record, ci=True) for s in seeds]
        if any(e is None for e in estimates):
            continue
        values = {m: np.array([getattr(e, m) for e in estimates]) for m, _ in METRICS}
        half = {m: float(np.mean([(e.ci[m].hi - e.ci[m].lo) / 2 if e.ci else np.nan
                                  for e in estimates])) for m, _ in METRICS}
        out.append(SeedGroup(spec, protocol, seeds, values, half,
                             tuple(by_seed[s].ref for s in seeds)))
    return out


def verdict(a: SeedGroup, b: SeedGroup, metric: str) -> str:
    """'difference' or 'within noise' (and why) for the gap between two groups' means."""
    gap = abs(a.mean(metric) - b.mean(metric))
    spread = max(a.spread(metric), b.spread(metric))
    interval = a.half_width[metric] + b.half_width[metric]
    if np.isnan(interval):
        return "no bootstrap (schema 1)"
    if gap > spread and gap > interval:
        return "difference"
    return "within seed spread" if gap <= spread else "within bootstrap interval"


def seeds(inputs: Inputs, ci: bool) -> Table:
    columns = [Column("method", "method"), Column("protocol", "protocol"),
               Column("seeds", "training seeds")]
    for key, title in METRICS:
        columns += [Column(f"{key}_mean", f"{title} mean", "number"),
                    Column(f"{key}_min", f"{title} min", "number"),
                    Column(f"{key}_max", f"{title} max", "number")]
    columns += [Column("versus", "versus"), Column("r1_gap", "R@1 gap", "delta"),
                Column("r1_verdict", "R@1: a difference?"), Column("records", "records")]
    table = Table("seeds", "Training-seed spread: mean and min-max over seeds, and which gaps "
                  "between methods are differences", columns,
                  notes=["Records of one cell that differ in the training seed alone are grouped; "
                         "R@1 gap = this method's mean - the other's, in percentage points.",
                         "A gap is a difference only when it exceeds both methods' seed range "
                         "(max - min) and the sum of their 95% query-bootstrap half-widths."])
    groups = seed_groups(inputs)
    if not groups:
        table.notes.append("No cell has records of several training seeds yet: `vinebench suite "
                           "run seed_spread --out results/twin` makes them.")
    for g in groups:
        row = {"method": g.spec, "protocol": g.protocol, "seeds": ", ".join(map(str, g.seeds)),
               "records": ", ".join(g.refs)}
        for key, _ in METRICS:
            v = g.values[key]
            row |= {f"{key}_mean": g.mean(key), f"{key}_min": float(v.min()),
                    f"{key}_max": float(v.max())}
        others = [o for o in groups if o.protocol == g.protocol and o.spec != g.spec]
        if not others:
            table.rows.append(row)
        for other in others:
            table.rows.append({**row, "versus": other.spec,
                               "r1_gap": g.mean("r1") - other.mean("r1"),
                               "r1_verdict": verdict(g, other, "r1")})
    return table
