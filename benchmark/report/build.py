"""Everything `vinebench report` writes, into one output folder:

    report.md                      every selected table and figure, to read beside the paper
    tables/<name>.md|.tex|.csv     one file per table and format
    figures/<name>.png|.pdf        heatmaps, Recall@N curves, latency
    leaderboard.md|.csv|.tex       the standings
    index.html                     the leaderboard page (figures linked from figures/)
    report-manifest.json           the files above that the report wrote, so that the next report
                                   removes those it does not write again, and nothing else

A report is built in a temporary folder inside the output folder and moved into place in one
stretch that Ctrl-C and SIGTERM wait for: the output holds the earlier report or the new one,
never a mix.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from vinebench.atomic import atomic_write_bytes, atomic_write_text, build_dir, check_writable
from vinebench.errors import VinebenchError, file_system_error, unknown_name
from vinebench.interrupts import signals_held
from vinebench.report import FORMATS, PARTS, budget, figure_parts, paper, seeds, vineyard
from vinebench.report import figures as figs
from vinebench.report.figures import Figure
from vinebench.report.inputs import Inputs, collect, source_names
from vinebench.report.leaderboard import leaderboard, page
from vinebench.report.render import csv_text, latex, markdown
from vinebench.report.summary import Summary, summarise
from vinebench.report.table import Table, without_intervals
from vinebench.report.tables import PAPER_TABLES, TABLES

MANIFEST = "report-manifest.json"
STAGE_PREFIX = ".vinebench-report-"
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
    if "vineyard" in parts:
        tables += vineyard.tables(inputs)
    summary = summarise(inputs)
    pending = figure_parts.waiting_figures(inputs, parts, summary)
    figures = figure_parts.figures(inputs, parts, summary) if set(formats) & set(FIGURE_FORMATS) else {}
    files = {name: os.path.relpath(Path(folder).resolve(), out.resolve()).replace(os.sep, "/")
             for name, folder in zip(source_names([Path(f) for f in folders]), folders)}

    stage = build_dir(out, STAGE_PREFIX, "the report")
    try:
        written: list[str] = []

        def write(rel: str, data: str | bytes) -> None:
            if isinstance(data, bytes):
                atomic_write_bytes(stage / rel, data)
            else:
                atomic_write_text(stage / rel, data)
            written.append(rel)

        _write_parts(write, inputs, parts, tables, figures, formats, ci, summary, pending, files)
        with signals_held():
            report.removed = _commit(stage, out, written, formats, whole=only is None)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    report.written = [out / rel for rel in written]
    return report


def _write_parts(write, inputs: Inputs, parts: Sequence[str], tables: list[Table],
                 figures: dict[str, list[Figure]], formats: Sequence[str], ci: bool,
                 summary: Summary, pending: Sequence[tuple[str, str]],
                 files: dict[str, str]) -> None:
    for table in tables:
        _write_table(write, f"tables/{table.name}", table, formats)
        if "tex" in formats and table.name in PAPER_TABLES and any(
                c.kind == "interval" for c in table.columns):
            write(f"tables/{table.name}-no-ci.tex", latex(without_intervals(table)))
    for fig in (f for group in figures.values() for f in group):
        for fmt in FIGURE_FORMATS:
            if fmt in formats:
                write(f"figures/{fig.name}.{fmt}", figs.render(fig.figure, fmt))
    shown = [f for group in figures.values() for f in group] if "png" in formats else []
    if "leaderboard" in parts:
        board = leaderboard(inputs, ci)
        _write_table(write, "leaderboard", board, formats)
        if "html" in formats:
            write("index.html", page(board, inputs, shown, [t for t in tables if t.name in PAPER_TABLES],
                                     summary, pending, files))
    if "md" in formats:
        write("report.md", _report_markdown(inputs, tables, figures if "png" in formats else {},
                                            summary, pending))


def _commit(stage: Path, out: Path, written: Sequence[str], formats: Sequence[str],
            whole: bool) -> list[Path]:
    """Move the staged files into `out`, then remove the files of the earlier report (as its
    manifest lists them) that a whole report of the same formats did not write again; the new
    manifest lists what the report now holds. Returns the paths removed."""
    earlier = _manifest_files(out)
    new = set(written)
    stale = sorted(rel for rel in earlier - new
                   if whole and PurePosixPath(rel).suffix.lstrip(".") in formats)
    for rel in written:
        target = out / rel
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / rel, target)
        except OSError as exc:
            raise file_system_error(exc, "write", target) from None
    kept = sorted(new | (earlier - set(stale)))
    atomic_write_text(out / MANIFEST, json.dumps({"files": kept}, indent=1, allow_nan=False) + "\n")
    removed = []
    for rel in stale:
        path = out / rel
        if path.is_file():
            path.unlink()
            removed.append(path)
    return removed


def _manifest_files(out: Path) -> set[str]:
    """The files an earlier report in `out` recorded as its own (none when it kept no manifest,
    or an unreadable one): plain relative paths inside `out` only."""
    try:
        doc = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return set()
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, list):
        return set()
    return {f for f in files if isinstance(f, str) and f and not PurePosixPath(f).is_absolute()
            and ".." not in PurePosixPath(f).parts and f != MANIFEST}


def _write_table(write, stem: str, table: Table, formats: Sequence[str]) -> None:
    renderers = {"md": markdown, "tex": latex, "csv": csv_text}
    for fmt in TABLE_FORMATS:
        if fmt in formats:
            write(f"{stem}.{fmt}", renderers[fmt](table))


def _report_markdown(inputs: Inputs, tables: Sequence[Table], figures: dict[str, list[Figure]],
                     summary: Summary, pending: Sequence[tuple[str, str]]) -> str:
    synthetic = sum(e.synthetic for e in inputs.entries)
    lines = ["# vinebench report", "",
             f"Generated by `vinebench report` from {len(inputs.entries)} result records "
             f"({synthetic} on a synthetic twin, {len(inputs.entries) - synthetic} on real data), "
             f"beside the published numbers of {paper.PAPER}.", "",
             "## Summary", "", *(f"- {line}" for line in summary.sentences()), ""]
    for table in summary.tables():
        lines += [markdown(table, level=3), ""]
    for fig in figures.get("summary", []):
        lines += [f"![{fig.title}](figures/{fig.name}.png)", ""]
    if pending:
        lines += ["### Figures not drawn yet", ""]
        lines += [f"- `{name}`: waits for {what}." for name, what in pending]
        lines.append("")
    placed: set[str] = {"summary"}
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
