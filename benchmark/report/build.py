"""Everything `vinebench report` writes, into one output folder:

    report.md                      every selected table and figure, to read beside the paper
    tables/<name>.md|.tex|.csv     one file per table and format
    figures/<name>.png|.pdf        heatmaps, Recall@N curves, latency
    leaderboard.md|.csv|.tex       the standings
    index.html                     the leaderboard page (figures linked from figures/)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vinebench.atomic import atomic_write_bytes, atomic_write_text, check_writable
from vinebench.errors import VinebenchError, unknown_name
from vinebench.report import FORMATS, PARTS, budget, paper, seeds
from vinebench.report import figures as figs
from vinebench.report.figures import Figure
from vinebench.report.inputs import Inputs, collect
from vinebench.report.leaderboard import leaderboard, page
from vinebench.report.render import csv_text, latex, markdown
from vinebench.report.tables import PAPER_TABLES, TABLES, Table, season_groups

TABLE_FORMATS = ("md", "tex", "csv")
FIGURE_FORMATS = ("png", "pdf")


@dataclass
class Report:
    inputs: Inputs
    written: list[Path] = field(default_factory=list)
    removed: list[Path] = field(default_factory=list)


def parse_formats(text: str) -> tuple[str, ...]:
    formats = tuple(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    for f in formats:
        if f not in FORMATS:
            raise unknown_name(f"--format {f!r} is not a format the report writes", f, FORMATS,
                               f"use some of {','.join(FORMATS)}")
    if not formats:
        raise VinebenchError(f"--format names no format: use some of {','.join(FORMATS)}")
    return formats


def check_parts(only: Sequence[str] | None) -> tuple[str, ...]:
    if not only:
        return PARTS
    for name in only:
        if name not in PARTS:
            raise unknown_name(f"--only {name!r} is not a part of the report", name, PARTS,
                               f"the parts are {', '.join(PARTS)}")
    return tuple(p for p in PARTS if p in only)


def build_report(folders: Sequence[Path], out: Path, only: Sequence[str] | None = None,
                 ci: bool = False, formats: Sequence[str] = FORMATS) -> Report:
    parts = check_parts(only)
    formats = tuple(formats)
    out = check_writable(Path(out), "--out")
    inputs = collect([Path(f) for f in folders])
    report = Report(inputs)
    studies = {**TABLES, "seeds": seeds.seeds, "budget": budget.budget}
    tables = [studies[name](inputs, ci) for name in PARTS if name in studies and name in parts]
    figures = _figures(inputs, parts) if set(formats) & set(FIGURE_FORMATS) else {}

    def write(rel: str, data: str | bytes) -> None:
        path = out / rel
        if isinstance(data, bytes):
            atomic_write_bytes(path, data)
        else:
            atomic_write_text(path, data)
        report.written.append(path)

    for table in tables:
        _write_table(write, f"tables/{table.name}", table, formats)
    for fig in (f for group in figures.values() for f in group):
        for fmt in FIGURE_FORMATS:
            if fmt in formats:
                write(f"figures/{fig.name}.{fmt}", figs.render(fig.figure, fmt))
    shown = [f for group in figures.values() for f in group] if "png" in formats else []
    if "leaderboard" in parts:
        board = leaderboard(inputs, ci)
        _write_table(write, "leaderboard", board, formats)
        if "html" in formats:
            write("index.html", page(board, inputs, shown, [t for t in tables if t.name in PAPER_TABLES]))
    if "md" in formats:
        write("report.md", _report_markdown(inputs, tables, figures if "png" in formats else {}))
    if only is None:
        report.removed = _remove_stale(out, report.written, formats)
    return report


def _write_table(write, stem: str, table: Table, formats: Sequence[str]) -> None:
    renderers = {"md": markdown, "tex": latex, "csv": csv_text}
    for fmt in TABLE_FORMATS:
        if fmt in formats:
            write(f"{stem}.{fmt}", renderers[fmt](table))


def _figures(inputs: Inputs, parts: Sequence[str]) -> dict[str, list[Figure]]:
    """The figures of each selected part, in report order."""
    from vinebench.protocols.suites import SUITES

    out: dict[str, list[Figure]] = {}
    for part, suite_name in (("months", "paper_months"), ("packages", "paper_packages")):
        if part not in parts:
            continue
        suite = SUITES[suite_name]
        (paper_protocol,) = suite.protocols
        group = out.setdefault(part, [])
        groups = season_groups(paper_protocol)
        labels = [label for label, _ in groups]
        published = paper.seasons(part)
        title = f"{', '.join(suite.methods)} on {paper_protocol}, as published"
        group.append(Figure(f"heatmap-{paper_protocol}-paper", title, figs.draw(
            figs.heatmap, title, [("paper", figs.season_matrices(None, labels, published))], groups)))
        for entry in inputs.entries:
            if entry.family != "seasonal" or not entry.protocol.endswith(f"_{part}"):
                continue
            groups = season_groups(entry.protocol)
            labels = [label for label, _ in groups]
            rows = [("ours", figs.season_matrices(entry, labels, None))]
            if entry.spec in suite.methods and entry.protocol == paper_protocol:
                rows.append(("paper", figs.season_matrices(None, labels, published)))
            title = f"{figs.describe(entry)} on {entry.protocol}"
            group.append(Figure(f"heatmap-{entry.protocol}-{entry.spec}-{entry.slug}", title,
                                figs.draw(figs.heatmap, title, rows, groups)))
    if "curves" in parts:
        group = out.setdefault("curves", [])
        by_protocol: dict[str, list] = {}
        for entry in inputs.entries:
            by_protocol.setdefault(entry.protocol, []).append(entry)
        for protocol, entries in sorted(by_protocol.items()):
            if len({e.spec for e in entries}) >= 2:
                title = f"Recall@N on {protocol}"
                group.append(Figure(f"curves-{protocol}", title,
                                    figs.draw(figs.recall_curves, title, entries)))
    if "design" in parts:
        suite = SUITES["paper_design"]
        entries = [e for e in inputs.entries
                   if e.spec in suite.methods and e.protocol in suite.protocols]
        if entries:
            title = f"Recall@N of the design choices on {', '.join(suite.protocols)}"
            out.setdefault("design", []).append(
                Figure("curves-design", title, figs.draw(figs.recall_curves, title, entries)))
    if "budget" in parts:
        out["budget"] = budget.figures(inputs)
    if "latency" in parts and inputs.latency:
        out.setdefault("latency", []).append(
            Figure("latency", "Embedding latency versus points per cloud",
                   figs.draw(figs.latency, inputs.latency)))
    return out


def _report_markdown(inputs: Inputs, tables: Sequence[Table], figures: dict[str, list[Figure]]
                     ) -> str:
    synthetic = sum(e.synthetic for e in inputs.entries)
    lines = ["# vinebench report", "",
             f"Generated by `vinebench report` from {len(inputs.entries)} result records "
             f"({synthetic} on a synthetic twin, {len(inputs.entries) - synthetic} on real data), "
             f"beside the published numbers of {paper.PAPER}.", ""]
    placed: set[str] = set()
    for table in tables:
        lines += [markdown(table), ""]
        for fig in figures.get(table.name, []):
            lines += [f"![{fig.title}](figures/{fig.name}.png)", ""]
        placed.add(table.name)
    for part, group in figures.items():
        if part in placed:
            continue
        lines += [f"## Recall@N curves" if part == "curves" else f"## {part}", ""]
        for fig in group:
            lines += [f"![{fig.title}](figures/{fig.name}.png)", ""]
    if inputs.skipped:
        lines += ["## Files skipped", ""]
        lines += [f"- `{s.source}`: {s.reason}" for s in inputs.skipped]
        lines.append("")
    return "\n".join(lines)


def _remove_stale(out: Path, written: Sequence[Path], formats: Sequence[str]) -> list[Path]:
    """Files of an earlier report in tables/ and figures/ that this one did not write again."""
    keep = set(written)
    removed = []
    for folder in ("tables", "figures"):
        root = out / folder
        if not root.is_dir():
            continue
        for path in sorted(root.iterdir()):
            if path.is_file() and path.suffix.lstrip(".") in formats and path not in keep:
                path.unlink()
                removed.append(path)
    return removed
