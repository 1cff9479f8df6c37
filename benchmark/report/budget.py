"""The budget study: test Recall@1 of the headline pair against the training clouds seen.

Its records are those of suite `budget_blt` (protocols/suites.py): each method's record of the
recipe's training and those continued to k times its epochs (`<method>-epochs<N>.json`), which
share the plan in all but the epochs. The figure puts them on a log axis of training clouds beside
the paper's budget (the paper recipe's epochs x the cell's training scans, which a full epoch
draws once each); the table lists the points and says whether the gap between the two methods
grows, shrinks or flips from the smallest to the largest budget both reached. With fewer than two
budgets of each method there is no figure: the table names the records it waits for.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from vinebench.hashing import config_hash
from vinebench.report.aggregate import estimate
from vinebench.report.figures import Figure, _figure, draw
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.style import method_style, protocol_title
from vinebench.report.table import Column, Table

SUITE = "budget_blt"
RECIPE_FOR_NAMES = "cpu"  # the recipe the waiting records are named after when none exists yet


@dataclass(frozen=True)
class Point:
    entry: Entry
    epochs: int
    clouds: int
    estimated: bool  # clouds from the plan (a record made before records counted them)
    r1: float
    r1pct: float


def _suite():
    from vinebench.protocols.suites import SUITES

    return SUITES[SUITE]


def figure_name() -> str:
    (protocol,) = _suite().protocols
    return f"budget-{protocol}"


def plan_clouds(settings: dict, train_scans: int, capped: bool = True) -> int:
    """The clouds a training plan's settings draw from `train_scans` training scans: epochs x the
    clouds of an epoch (every scan once, or for quadruplet training every tuple's clouds; at most
    max_batches x batch_size clouds when `capped` and the plan caps its batches)."""
    q = settings.get("quadruplets")
    epoch = train_scans * ((2 + q["positives"] + q["negatives"]) if q else 1)
    if capped and settings.get("max_batches"):
        epoch = min(epoch, settings["max_batches"] * settings["batch_size"])
    return int(settings["epochs"] * epoch)


def train_scans(record: dict) -> int:
    return sum(split.get("train") or 0 for split in record["splits"])


def planned_clouds(record: dict) -> int:
    """The clouds a record's training drew, from its plan (`plan_clouds` of its training scans)."""
    return plan_clouds(record["training"]["plan"]["settings"], train_scans(record))


def _chain_key(record: dict) -> str:
    plan = json.loads(json.dumps(record["training"]["plan"], allow_nan=False))
    plan["settings"].pop("epochs", None)
    return config_hash(plan)


def points(inputs: Inputs) -> dict[str, list[Point]]:
    """Each headline method's budget points on the suite's protocol (the recipe's seed, the
    longest chain of plans equal but for the epochs), by clouds seen."""
    from vinebench.train.recipes import recipe

    suite = _suite()
    (protocol,) = suite.protocols
    out: dict[str, list[Point]] = {}
    for spec in suite.methods:
        chains: dict[str, list[Point]] = {}
        for entry in inputs.entries:
            training = entry.record.get("training")
            if entry.spec != spec or entry.protocol != protocol or not training:
                continue
            name = training.get("recipe")
            if name not in ("paper", "cpu", "smoke") or training.get("seed") != recipe(name).seed:
                continue
            est = estimate(entry.record)
            if est is None:
                continue
            clouds = training.get("clouds_seen")
            chains.setdefault(_chain_key(entry.record), []).append(Point(
                entry, int(training["plan"]["settings"]["epochs"]),
                int(clouds) if clouds is not None else planned_clouds(entry.record),
                clouds is None, est.r1, est.r1pct))
        if chains:
            best = max(chains.values(), key=lambda c: (len({p.epochs for p in c}), -len(c)))
            out[spec] = sorted(best, key=lambda p: (p.clouds, p.entry.key))
    return out


def paper_budget(spec: str, record: dict) -> tuple[int, int]:
    """(the paper recipe's epochs for `spec`, the clouds it draws from the cell's training
    scans)."""
    from dataclasses import asdict

    from vinebench.train.recipes import recipe

    settings = asdict(recipe("paper").plan(spec).settings)
    return settings["epochs"], plan_clouds(settings, train_scans(record), capped=False)


def trend(found: dict[str, list[Point]]) -> str | None:
    """One sentence: whether the first method's lead over the second grows, shrinks or flips
    from the smallest to the largest number of epochs both reached (None: fewer than two)."""
    a_spec, b_spec = _suite().methods
    a = {p.epochs: p.r1 for p in found.get(a_spec, [])}
    b = {p.epochs: p.r1 for p in found.get(b_spec, [])}
    common = sorted(set(a) & set(b))
    if len(common) < 2:
        return None
    first, last = common[0], common[-1]
    g0, g1 = a[first] - b[first], a[last] - b[last]
    if g0 * g1 < 0:
        change = "flips"
    elif abs(g1) > abs(g0):
        change = "grows"
    else:
        change = "shrinks"
    return (f"From {first} to {last} epochs the Recall@1 gap of {a_spec} over {b_spec} {change}: "
            f"{g0:+.2f} to {g1:+.2f} points.")


def waiting_for(found: dict[str, list[Point]]) -> list[str]:
    """The record files the figure still needs (results folder relative), suite order."""
    from vinebench.suite import cell_variants

    suite = _suite()
    (protocol,) = suite.protocols
    have = {p.entry.source.split("/", 1)[-1].rsplit("/", 1)[-1]
            for pts in found.values() for p in pts}
    out = []
    for spec in suite.methods:
        for _, fields in cell_variants(suite, spec, {"recipe": RECIPE_FOR_NAMES}):
            name = f"{spec}{'-epochs%d' % fields['epochs'] if fields else ''}.json"
            if name not in have:
                out.append(f"blt/{protocol}/{name}")
    return out


def budget(inputs: Inputs, ci: bool) -> Table:
    (protocol,) = _suite().protocols
    table = Table("budget", f"Training budget on {protocol}: test Recall@1 against the training "
                  "clouds seen", [Column("method", "method"), Column("epochs", "epochs", "count"),
                                  Column("clouds", "training clouds"),
                                  Column("r1", "R@1", "number"), Column("r1pct", "R@1%", "number"),
                                  Column("record", "record")])
    found = points(inputs)
    for spec, pts in found.items():
        for p in pts:
            table.rows.append({"method": spec, "epochs": p.epochs,
                               "clouds": f"~{p.clouds:,}" if p.estimated else f"{p.clouds:,}",
                               "r1": p.r1, "r1pct": p.r1pct, "record": p.entry.ref})
        epochs, clouds = paper_budget(spec, pts[0].entry.record)
        table.notes.append(f"{spec}: the paper's budget is {epochs} epochs over the cell's "
                           f"training scans = {clouds:,} clouds; the largest here is "
                           f"{pts[-1].clouds:,} "
                           f"({pts[-1].clouds / clouds:.2%} of it).")
    if any(p.estimated for pts in found.values() for p in pts):
        table.notes.append("~: counted from the plan (the record predates the training clouds "
                           "count): epochs x min(the clouds of the training scans, max batches "
                           "x batch size), a scan's clouds being its tuple's for quadruplet "
                           "training.")
    sentence = trend(found)
    if sentence is not None:
        table.notes.append(sentence)
    missing = waiting_for(found)
    if not has_figure(found):
        table.notes.append(f"Figure figures/{figure_name()}.png waits for the records "
                           f"{', '.join(missing)} (`vinebench suite run {SUITE} --out "
                           "results/twin`).")
    elif missing:
        table.notes.append(f"Not yet recorded: {', '.join(missing)}.")
    return table


def has_figure(found: dict[str, list[Point]]) -> bool:
    return all(len({p.epochs for p in found.get(spec, [])}) >= 2 for spec in _suite().methods)


def figures(inputs: Inputs) -> list[Figure]:
    """The budget figure, when each method has at least two budgets (else none)."""
    found = points(inputs)
    if not has_figure(found):
        return []
    (protocol,) = _suite().protocols
    title = f"{protocol_title(protocol)}: test Recall@1 against training clouds"
    return [Figure(figure_name(), title, draw(_plot, title, found))]


def _plot(title: str, found: dict[str, list[Point]]):
    fig = _figure(7.5, 4.8)
    ax = fig.subplots()
    for i, (spec, pts) in enumerate(found.items()):
        style = method_style(spec)
        colour = style.colour
        ax.plot([p.clouds for p in pts], [p.r1 for p in pts], linewidth=1.6, label=spec,
                **style.line())
        for p in pts:
            ax.annotate(f"{p.epochs} ep", (p.clouds, p.r1), textcoords="offset points",
                        xytext=(4, 4), fontsize=7.5, color=colour)
        epochs, clouds = paper_budget(spec, pts[0].entry.record)
        ax.axvline(clouds, color=colour, linestyle=":", linewidth=1.2)
        ax.text(clouds, 2 + 8 * i, f" paper: {epochs} epochs\n x {clouds // epochs:,} clouds",
                color=colour, fontsize=7.5, rotation=90, va="bottom", ha="right")
    ax.set_xscale("log")
    ax.set_ylim(0, 100)
    ax.set_xlabel("training clouds seen (log)")
    ax.set_ylabel("test Recall@1 (%)")
    ax.set_title(title)
    ax.grid(True, color="#e0e0e0", linewidth=0.6)
    ax.legend(loc="upper left", frameon=True)
    return fig
