"""What the report's numbers mean, computed from the paper tables (so from the records): how many
of the paper's cells hold a number, whether the twin ranks methods as the paper does, how much
easier the twin is, what training the learned cells had, and what the numbers can be cited for.

Coverage counts a table's rows: a row is one cell (method x dataset, or a split of a record), and
it holds a number when a record gives its Recall@1% or Recall@1 (for the parameter table: when a
record gives the count). Rank agreement is Kendall's tau-b between the twin's and the paper's
Recall@1% over the rows of one table and dataset that have both numbers (the first record of a
cell when it has several). Hardness is the median twin - paper difference over the handcrafted
methods' rows (not trained, so the difference is the data's alone, not a training budget's).
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field

from vinebench.report.budget import plan_clouds, train_scans
from vinebench.report.figures import Pair
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.table import OTHER_TWIN, Column, Table
from vinebench.report.tables import PAPER_TABLES

RANKED_TABLES = ("backbones", "dimensionality", "design", "months", "packages")
# The row keys that name a cell within its table and dataset.
CELL_KEYS = {"backbones": ("method",), "dimensionality": ("dims", "tested_on"), "design": ("method",),
             "months": ("method", "trained_on", "tested_on"),
             "packages": ("method", "trained_on", "tested_on")}
NOT_RANKED = "random"  # its paper numbers are not published, and its twin numbers are chance


@dataclass(frozen=True)
class Coverage:
    table: str
    learned: int
    learned_total: int
    cells: int
    total: int


@dataclass(frozen=True)
class Agreement:
    table: str
    dataset: str
    n: int
    tau: float | None
    best_twin: str
    best_paper: str


@dataclass(frozen=True)
class Hardness:
    dataset: str
    metric: str
    median: float
    n: int


@dataclass(frozen=True)
class Budget:
    method: str
    recipe: str
    records: int
    epochs: str
    paper_epochs: str
    share_lo: float | None  # percent of the paper recipe's training clouds
    share_hi: float | None


@dataclass
class Summary:
    records: int
    synthetic: int
    coverage: list[Coverage] = field(default_factory=list)
    agreement: list[Agreement] = field(default_factory=list)
    hardness: list[Hardness] = field(default_factory=list)
    budget: list[Budget] = field(default_factory=list)
    pairs: list[Pair] = field(default_factory=list)  # the cells with a twin and a paper number
    other_twin: list[str] = field(default_factory=list)  # records on another twin than their table's

    def citation(self) -> str:
        """One plain sentence on what the numbers can and cannot be cited for."""
        if not self.records:
            return ("There are no records yet: only the paper's published numbers are shown, and "
                    "nothing here can be cited as a measurement.")
        learned = sum(c.learned for c in self.coverage)
        learned_total = sum(c.learned_total for c in self.coverage)
        shares = [b.share_hi for b in self.budget if b.share_hi is not None]
        budget = (f", trained on at most {_share(max(shares))} of the paper's training clouds"
                  if shares and max(shares) < 99.5 else "")
        if self.synthetic == self.records:
            return (f"All {self.records} records were made on vinebench's synthetic twins and "
                    f"{learned} of the paper's {learned_total} learned cells hold a number{budget}: "
                    "cite them for how the methods compare on the twins and for the harness "
                    "itself, never as a reproduction of the paper's numbers or as results on the "
                    "real vineyards.")
        return (f"{self.records - self.synthetic} of the {self.records} records were made on real "
                f"data{budget}: only those rows, with their recipe and intervals, can be cited as "
                "measurements of the methods; rows from the synthetic twin say how the methods "
                "compare on the twin, not on the vineyards.")

    def tables(self) -> list[Table]:
        coverage = Table("summary-coverage", "Coverage of the paper's tables",
                         [Column("table", "paper table"), Column("learned", "learned cells"),
                          Column("cells", "all cells")],
                         [{"table": c.table, "learned": f"{c.learned}/{c.learned_total}",
                           "cells": f"{c.cells}/{c.total}"} for c in self.coverage],
                         ["A cell holds a number when a record gives its Recall@1% or Recall@1 "
                          "(the parameter table: its count); learned cells are those of trained "
                          "methods."])
        agreement = Table("summary-agreement", "Rank agreement with the paper (Recall@1%)",
                          [Column("table", "paper table"), Column("dataset", "dataset"),
                           Column("n", "cells", "count"), Column("tau", "Kendall tau", "number"),
                           Column("best_twin", "best on the twin"),
                           Column("best_paper", "best in the paper")],
                          [vars(a) for a in self.agreement],
                          ["Kendall's tau-b between the twin's and the paper's Recall@1% over the "
                           "cells that have both (1: the same order, 0: unrelated, -1: reversed); "
                           "'—' where fewer than 2 cells have both."])
        hardness = Table("summary-hardness", "How hard the twin is against the paper",
                         [Column("dataset", "dataset"), Column("metric", "metric"),
                          Column("median", "median twin - paper", "delta"),
                          Column("n", "cells", "count")],
                         [vars(h) for h in self.hardness],
                         ["Median twin - paper difference of the handcrafted methods, in "
                          "percentage points: positive means the twin is easier than the real "
                          "data (these methods are not trained, so no training budget enters)."])
        budget = Table("summary-budget", "Training budget of the learned cells",
                       [Column("method", "method"), Column("recipe", "recipe"),
                        Column("records", "records", "count"), Column("epochs", "epochs"),
                        Column("paper_epochs", "paper's epochs"),
                        Column("share", "share of the paper's training clouds")],
                       [{"method": b.method, "recipe": b.recipe, "records": b.records,
                         "epochs": b.epochs, "paper_epochs": b.paper_epochs,
                         "share": _share_range(b.share_lo, b.share_hi)} for b in self.budget],
                       ["Training clouds: epochs x clouds per epoch (the whole training set, or "
                        "the recipe's cap of batches x batch size; x the tuple size for "
                        "quadruplet training), against the paper recipe on the same training "
                        "set."])
        return [t for t in (coverage, agreement, hardness, budget) if t.rows]

    def sentences(self) -> list[str]:
        out = [f"{self.records} result records, {self.synthetic} of them on a synthetic twin."]
        cov = ", ".join(f"{c.table} {c.learned}/{c.learned_total}" for c in self.coverage)
        held = sum(1 for c in self.coverage if c.learned)
        out.append(f"Learned cells with a number, per paper table: {cov} "
                   f"({held} of {len(self.coverage)} tables hold learned numbers).")
        ranked = [a for a in self.agreement if a.tau is not None]
        if ranked:
            out.append("Rank agreement with the paper (Kendall tau of Recall@1%): " + ", ".join(
                f"{a.table} {a.dataset} {a.tau:.2f}" for a in ranked) + ".")
        overall = [h for h in self.hardness if h.dataset == "all"]
        if overall:
            out.append("The twin against the paper, handcrafted methods: median difference " +
                       ", ".join(f"{h.median:+.2f} points in {h.metric}" for h in overall) + ".")
        if self.other_twin:
            out.append(f"Made on another twin than their table's, the one its newest records "
                       f"used (another dataset fingerprint, flagged in the table; run them again "
                       f"to bring them onto it): {', '.join(self.other_twin)}.")
        out.append(self.citation())
        return out


def _share(value: float) -> str:
    return f"{value:.2g}%" if value < 10 else f"{value:.0f}%"


def _share_range(lo: float | None, hi: float | None) -> str:
    if lo is None or hi is None:
        return "the record does not say"
    return _share(lo) if _share(lo) == _share(hi) else f"{_share(lo)} to {_share(hi)}"


def kendall_tau(xs: Sequence[float], ys: Sequence[float]) -> float | None:
    """Kendall's tau-b (ties counted in neither order); None when either side is all ties."""
    concordant = discordant = ties_x = ties_y = 0
    for i, j in itertools.combinations(range(len(xs)), 2):
        a = (xs[i] > xs[j]) - (xs[i] < xs[j])
        b = (ys[i] > ys[j]) - (ys[i] < ys[j])
        if a == 0 and b == 0:
            continue
        if a == 0:
            ties_x += 1
        elif b == 0:
            ties_y += 1
        elif a == b:
            concordant += 1
        else:
            discordant += 1
    denominator = math.sqrt((concordant + discordant + ties_x) * (concordant + discordant + ties_y))
    return (concordant - discordant) / denominator if denominator else None


def _learned(spec: str) -> bool:
    from vinebench.registry import parse_method_spec
    from vinebench.report.tables import method_meta

    meta = method_meta(parse_method_spec(spec)[0])
    return bool(meta is not None and meta.learned)


def _has_number(table: Table, row: dict) -> bool:
    if table.name == "params":
        return str(row.get("source", "")).startswith("#")
    return row.get("r1") is not None or row.get("r1pct") is not None


def _paper_cells(table: Table) -> list[dict]:
    """The rows of `table` that are cells of the paper's table: every row, but in the parameter
    table (whose rows are the methods recorded) only the methods the paper counted."""
    if table.name == "params":
        return [r for r in table.rows if r.get("params_paper") is not None]
    return table.rows


def coverage(tables: Sequence[Table]) -> list[Coverage]:
    out = []
    for table in tables:
        cells = _paper_cells(table)
        learned = [r for r in cells if _learned(r["method"])]
        out.append(Coverage(table.name, sum(_has_number(table, r) for r in learned), len(learned),
                            sum(_has_number(table, r) for r in cells), len(cells)))
    return out


def _label(table: str, row: dict) -> str:
    return " ".join(str(row[k]) for k in CELL_KEYS[table])


def agreement(tables: Sequence[Table]) -> list[Agreement]:
    from vinebench.report.style import dataset_title

    out = []
    for table in tables:
        if table.name not in RANKED_TABLES:
            continue
        groups: dict[str, dict[str, dict]] = {}
        for row in table.rows:
            dataset = row.get("dataset") or dataset_title(_protocol_of(table))
            cells = groups.setdefault(dataset, {})
            label = _label(table.name, row)
            if (row["method"] != NOT_RANKED and row.get("r1pct") is not None
                    and row.get("r1pct_paper") is not None and label not in cells):
                cells[label] = row
        for dataset, cells in groups.items():
            labels = list(cells)
            ours = [cells[k]["r1pct"] for k in labels]
            theirs = [cells[k]["r1pct_paper"] for k in labels]
            tau = kendall_tau(ours, theirs) if len(labels) >= 2 else None
            best = (lambda values: labels[values.index(max(values))]) if labels else (lambda _: "—")
            out.append(Agreement(table.name, dataset, len(labels), tau, best(ours), best(theirs)))
    return out


def _protocol_of(table: Table) -> str:
    from vinebench.protocols.suites import SUITES

    suite = {"dimensionality": "paper_dimensionality", "design": "paper_design",
             "months": "paper_months", "packages": "paper_packages"}.get(table.name)
    return SUITES[suite].protocols[0] if suite else table.name


def hardness(tables: Sequence[Table]) -> list[Hardness]:
    from vinebench.report.style import dataset_title

    deltas: dict[tuple[str, str], list[float]] = {}
    for table in tables:
        for row in table.rows:
            if _learned(row["method"]) or row["method"] == NOT_RANKED:
                continue
            dataset = row.get("dataset") or dataset_title(_protocol_of(table))
            for key, metric in (("r1pct", "R@1%"), ("r1", "R@1")):
                delta = row.get(f"{key}_delta")
                if delta is not None:
                    deltas.setdefault((dataset, metric), []).append(delta)
                    deltas.setdefault(("all", metric), []).append(delta)
    order = sorted(deltas, key=lambda k: (k[0] == "all", k[0], k[1] != "R@1%"))
    return [Hardness(d, m, statistics.median(deltas[(d, m)]), len(deltas[(d, m)])) for d, m in order]


def budget(entries: Sequence[Entry]) -> list[Budget]:
    from dataclasses import asdict

    from vinebench.train.recipes import recipe as get_recipe

    groups: dict[tuple[str, str], list[tuple[int | None, float | None, int | None]]] = {}
    for entry in entries:
        if not entry.learned:
            continue
        settings = ((entry.record.get("training") or {}).get("plan") or {}).get("settings")
        train = train_scans(entry.record)
        paper_settings = asdict(get_recipe("paper").plan(entry.spec).settings)
        share = None
        if settings and train:
            share = 100.0 * plan_clouds(settings, train) / plan_clouds(
                paper_settings, train, capped=False)
        groups.setdefault((entry.spec, entry.recipe or "unknown"), []).append(
            (settings["epochs"] if settings else None, share, paper_settings["epochs"]))
    out = []
    for (spec, recipe), rows in sorted(groups.items()):
        shares = [s for _, s, _ in rows if s is not None]
        epochs = sorted({e for e, _, _ in rows if e is not None})
        out.append(Budget(spec, recipe, len(rows),
                          ", ".join(map(str, epochs)) or "the record does not say",
                          ", ".join(map(str, sorted({p for _, _, p in rows}))),
                          min(shares) if len(shares) == len(rows) else None,
                          max(shares) if len(shares) == len(rows) else None))
    return out


def paired(tables: Sequence[Table]) -> list[Pair]:
    """Every cell of the paper tables with both a twin and a paper number (not the prefix table,
    whose paper column is another network)."""
    from vinebench.report.style import dataset_title

    out = []
    for table in tables:
        if table.name not in RANKED_TABLES:
            continue
        for row in table.rows:
            for key in ("r1pct", "r1"):
                if row.get(key) is not None and row.get(f"{key}_paper") is not None:
                    out.append(Pair(row.get("dataset") or dataset_title(_protocol_of(table)),
                                    row["method"], key, row[key], row[f"{key}_paper"]))
    return out


def summarise(inputs: Inputs) -> Summary:
    tables = [build(inputs, False) for build in PAPER_TABLES.values()]
    in_tables = {row_entry for t in tables for row_entry in _entries_of(t, inputs)}
    return Summary(len(inputs.entries), sum(e.synthetic for e in inputs.entries),
                   coverage(tables), agreement(tables), hardness(tables),
                   budget([e for e in inputs.entries if e.key in in_tables]), paired(tables),
                   other_twin(tables))


def other_twin(tables: Sequence[Table]) -> list[str]:
    """'#n (method on protocol)' of each record a paper table flags as made on another twin."""
    found: dict[str, Entry] = {}
    for table in tables:
        for row in table.rows:
            entry = row.get("_entry")
            if entry is not None and OTHER_TWIN in str(row.get("notes", "")):
                found.setdefault(entry.ref, entry)
    return [f"{ref} ({e.spec} on {e.protocol})" for ref, e in found.items()]


def _entries_of(table: Table, inputs: Inputs) -> set[int]:
    """The keys of the records a table shows."""
    refs = {row.get("record") for row in table.rows} | {row.get("source") for row in table.rows}
    return {e.key for e in inputs.entries if e.ref in refs}
