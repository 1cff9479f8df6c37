"""The report's figures, registered like its tables: each part's name -> a `FigurePart` whose
`draw` makes the figures it can and whose `waits` names the records a figure it cannot draw yet
waits for. The seasonal heatmaps take the records of seasonal protocols (by their kind) whose
groups are those of the paper's protocol of the part."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from vinebench.errors import VinebenchError
from vinebench.report import budget, paper, vineyard
from vinebench.report import figures as figs
from vinebench.report.figures import Figure
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.style import protocol_title
from vinebench.report.summary import Summary
from vinebench.report.tables import PAPER_TABLES, season_groups

TWIN_VS_PAPER = "twin-vs-paper"
Waiting = list[tuple[str, str]]  # (figure, the records it waits for)


@dataclass(frozen=True)
class FigurePart:
    draw: Callable[[Inputs, Summary], dict[str, list[Figure]]]
    waits: Callable[[Inputs, Summary], Waiting] = lambda inputs, summary: []
    selected: Callable[[Sequence[str], str], bool] = lambda parts, name: name in parts


def _suite(name: str):
    from vinebench.protocols.suites import SUITES

    return SUITES[name]


def _summary(inputs: Inputs, summary: Summary) -> dict[str, list[Figure]]:
    if not summary.pairs:
        return {}
    return {"summary": [Figure(TWIN_VS_PAPER, "The twin's numbers against the paper's, every "
                               "cell with both", figs.draw(figs.twin_vs_paper, summary.pairs))]}


def _summary_waits(inputs: Inputs, summary: Summary) -> Waiting:
    return [] if summary.pairs else [(TWIN_VS_PAPER, "a record of a cell the paper publishes")]


def _of_groups(entry: Entry, groups) -> bool:
    """Whether a record is of a seasonal protocol over these groups (a protocol no longer
    registered is none)."""
    if entry.family != "seasonal":
        return False
    try:
        return season_groups(entry.protocol) == groups
    except VinebenchError:
        return False


def _seasons(part: str, suite_name: str) -> FigurePart:
    def draw(inputs: Inputs, summary: Summary) -> dict[str, list[Figure]]:
        suite = _suite(suite_name)
        (paper_protocol,) = suite.protocols
        groups = season_groups(paper_protocol)
        labels = [label for label, _ in groups]
        published = paper.seasons(part)
        title = f"{protocol_title(paper_protocol)}: {', '.join(suite.methods)} as published"
        group = [Figure(f"heatmap-{paper_protocol}-paper", title, figs.draw(
            figs.heatmap, title, [("paper", figs.season_matrices(None, labels, published))], groups))]
        for entry in inputs.entries:
            if not _of_groups(entry, groups):
                continue
            ours = figs.season_matrices(entry, labels, None)
            rows = [("twin" if entry.synthetic else "ours", ours)]
            if entry.spec in suite.methods and entry.protocol == paper_protocol:
                theirs = figs.season_matrices(None, labels, published)
                rows += [("paper", theirs), (f"{rows[0][0]}{figs.DIFFERENCE_SUFFIX}",
                                             figs.difference(ours, theirs))]
            title = f"{protocol_title(entry.protocol)}: {figs.describe(entry)}"
            group.append(Figure(f"heatmap-{entry.protocol}-{entry.spec}-{entry.slug}", title,
                                figs.draw(figs.heatmap, title, rows, groups)))
        return {part: group}

    def waits(inputs: Inputs, summary: Summary) -> Waiting:
        suite = _suite(suite_name)
        have = {(e.spec, e.protocol) for e in inputs.entries}
        missing = [(m, p) for m, p in suite.cells() if (m, p) not in have]
        if not missing:
            return []
        return [(f"the {figs.DIFFERENCE} heatmap of {suite.methods[0]} on {suite.protocols[0]}",
                 "a record of " + ", ".join(f"{m} on {p}" for m, p in missing))]

    return FigurePart(draw, waits)


def _curves(inputs: Inputs, summary: Summary) -> dict[str, list[Figure]]:
    group = []
    by_protocol: dict[str, list] = {}
    for entry in inputs.entries:
        by_protocol.setdefault(entry.protocol, []).append(entry)
    for protocol, entries in sorted(by_protocol.items()):
        if len({e.spec for e in entries}) >= 2:
            title = f"{protocol_title(protocol)}: Recall@N"
            seasonal = all(e.family == "seasonal" for e in entries)
            group.append(Figure(f"curves-{protocol}", title, figs.draw(
                figs.seasonal_curves if seasonal else figs.recall_curves, title, entries)))
    return {"curves": group}


def _design_entries(inputs: Inputs) -> list:
    suite = _suite("paper_design")
    return [e for e in inputs.entries if e.spec in suite.methods and e.protocol in suite.protocols]


def _design(inputs: Inputs, summary: Summary) -> dict[str, list[Figure]]:
    entries = _design_entries(inputs)
    if not entries:
        return {}
    (protocol,) = _suite("paper_design").protocols
    title = f"{protocol_title(protocol)}: Recall@N of the design choices"
    return {"design": [Figure("curves-design", title, figs.draw(figs.recall_curves, title, entries))]}


def _design_waits(inputs: Inputs, summary: Summary) -> Waiting:
    if _design_entries(inputs):
        return []
    suite = _suite("paper_design")
    return [("curves-design (the paper's design-choice Recall@N figure)",
             f"records of {', '.join(suite.methods)} on {', '.join(suite.protocols)}")]


def _budget_waits(inputs: Inputs, summary: Summary) -> Waiting:
    found = budget.points(inputs)
    if budget.has_figure(found):
        return []
    return [(f"{budget.figure_name()} (the training budget study)",
             "the records " + ", ".join(budget.waiting_for(found))
             + f" (`vinebench suite run {budget.SUITE} --out results/twin`)")]


def _latency(inputs: Inputs, summary: Summary) -> dict[str, list[Figure]]:
    if not inputs.latency:
        return {}
    return {"latency": [Figure("latency", "Embedding latency versus points per cloud",
                               figs.draw(figs.latency, inputs.latency))]}


def _latency_waits(inputs: Inputs, summary: Summary) -> Waiting:
    return [] if inputs.latency else [
        ("latency", "a `vinebench bench latency` output in a results folder")]


# In report order; the summary figure comes with any of the paper's tables.
FIGURES: dict[str, FigurePart] = {
    "summary": FigurePart(_summary, _summary_waits,
                          lambda parts, name: bool(set(parts) & set(PAPER_TABLES))),
    "months": _seasons("months", "paper_months"),
    "packages": _seasons("packages", "paper_packages"),
    "curves": FigurePart(_curves),
    "design": FigurePart(_design, _design_waits),
    "budget": FigurePart(lambda inputs, summary: {"budget": budget.figures(inputs)}, _budget_waits),
    "vineyard": FigurePart(lambda inputs, summary: vineyard.figures(inputs)),
    "latency": FigurePart(_latency, _latency_waits),
}
# The order the report lists the figures that wait for records in.
WAITING_ORDER = ("design", "months", "packages", "budget", "latency", "summary")


def figures(inputs: Inputs, parts: Sequence[str], summary: Summary) -> dict[str, list[Figure]]:
    """The figures of each selected part, in report order."""
    out: dict[str, list[Figure]] = {}
    for name, part in FIGURES.items():
        if part.selected(parts, name):
            for group, drawn in part.draw(inputs, summary).items():
                out.setdefault(group, []).extend(drawn)
    return out


def waiting_figures(inputs: Inputs, parts: Sequence[str], summary: Summary) -> Waiting:
    """(figure, the records it waits for) of each figure the report cannot draw yet."""
    return [wait for name in WAITING_ORDER if FIGURES[name].selected(parts, name)
            for wait in FIGURES[name].waits(inputs, summary)]
