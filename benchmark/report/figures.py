"""The report's figures (matplotlib without pyplot: no display, no global state), as PNG and PDF
with fixed metadata, so that the same records give the same files."""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vinebench.report import paper
from vinebench.report.aggregate import estimate
from vinebench.report.inputs import PAPER_RECIPE, Entry, LatencyRun
from vinebench.report.style import dataset_colour, device_label, method_style, protocol_title

if TYPE_CHECKING:
    from matplotlib.figure import Figure as MplFigure

DPI = 150
MAX_N = 25
CMAP = "viridis"
DIFF_CMAP = "RdBu_r"
MISSING_COLOUR = "#d9d9d9"
STYLE = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 8.5,
         "figure.facecolor": "white", "axes.facecolor": "white", "savefig.facecolor": "white",
         "axes.grid": False, "pdf.compression": 6}
# Metadata that would change from run to run (dates) or version to version (software) is left out.
METADATA = {"png": {"Software": None}, "pdf": {"Creator": None, "Producer": None,
                                               "CreationDate": None, "ModDate": None}}


@dataclass(frozen=True)
class Figure:
    """A figure to write as figures/<name>.<format>."""

    name: str
    title: str  # what the report says above it
    figure: MplFigure


def _figure(width: float, height: float):
    from matplotlib.figure import Figure as MplFigure

    return MplFigure(figsize=(width, height), dpi=DPI, layout="constrained")


def render(figure, fmt: str) -> bytes:
    import matplotlib.style

    out = io.BytesIO()
    with matplotlib.style.context(["default", STYLE]):
        figure.savefig(out, format=fmt, dpi=DPI, metadata=METADATA[fmt])
    return out.getvalue()


def draw(build, *args):
    """Build a figure under the report's style (fonts and sizes set before anything is drawn)."""
    import matplotlib.style

    with matplotlib.style.context(["default", STYLE]):
        return build(*args)


def describe(entry: Entry) -> str:
    data = "synthetic twin" if entry.synthetic else "real data"
    recipe = f", recipe {entry.recipe}" if entry.recipe not in (None, PAPER_RECIPE) else ""
    return f"{entry.spec}{entry.variant} {entry.ref} ({data}{recipe})"


def seasons_title(protocol: str) -> str:
    return protocol_title(protocol)


# ---- cross-season heatmaps ----------------------------------------------------------------------
def season_matrices(entry: Entry | None, labels: Sequence[str], published: dict | None
                    ) -> list[tuple[str, np.ndarray]]:
    """(panel title, matrix) of R@1% and R@1: ours from the entry, or the paper's."""
    panels = []
    for key, title in (("r1pct", "Recall@1%"), ("r1", "Recall@1")):
        m = np.full((len(labels), len(labels)), np.nan)
        for i, train in enumerate(labels):
            for j, test in enumerate(labels):
                if entry is not None:
                    est = estimate(entry.record, f"{train}->{test}")
                    value = getattr(est, key) if est is not None else None
                else:
                    value = getattr(published.get((train, test), paper.NOT_PUBLISHED), key)
                if value is not None:
                    m[i, j] = value
        panels.append((title, m))
    return panels


def group_name(label: str, members: Sequence[str]) -> str:
    """'june_last' -> 'June (last)'; a package of months -> 'Early\n(Feb-Apr)'."""
    name = label.replace("_", " (", 1) + ")" if "_" in label else label
    name = name[:1].upper() + name[1:]
    if len(members) > 1:
        name += f"\n({members[0][:3].title()}-{members[-1][:3].title()})"
    return name


def difference(ours: list[tuple[str, np.ndarray]], theirs: list[tuple[str, np.ndarray]]
               ) -> list[tuple[str, np.ndarray]]:
    """Panels of ours - theirs, metric by metric (NaN where either is missing)."""
    return [(metric, a - b) for (metric, a), (_, b) in zip(ours, theirs)]


DIFFERENCE = "twin - paper"
DIFFERENCE_SUFFIX = " - paper"  # a heatmap row named '<source> - paper' holds differences


def heatmap(title: str, rows: list[tuple[str, list[tuple[str, np.ndarray]]]],
            groups: Sequence[tuple[str, Sequence[str]]]):
    """One row of panels per source (ours, the paper), a shared 0-100 colour scale, values in
    the cells, grey where a value is missing; a row named '<source> - paper' holds differences,
    drawn on a diverging scale centred on 0, with its own colour bar."""
    from matplotlib import colormaps

    cmap = colormaps[CMAP].with_extremes(bad=MISSING_COLOUR)
    diff_cmap = colormaps[DIFF_CMAP].with_extremes(bad=MISSING_COLOUR)
    n = len(groups)
    side = 0.62 * n + 1.9
    fig = _figure(2 * side + 1.2, side * len(rows) + 0.5)
    axes = fig.subplots(len(rows), 2, squeeze=False)
    ticks = [group_name(label, members) for label, members in groups]
    image = diff_image = None
    for r, (source, panels) in enumerate(rows):
        for c, (metric, matrix) in enumerate(panels):
            ax = axes[r][c]
            if source.endswith(DIFFERENCE_SUFFIX):
                finite = np.abs(matrix[np.isfinite(matrix)])
                span = max(10.0, float(np.ceil(finite.max() / 10) * 10)) if finite.size else 10.0
                diff_image = ax.imshow(np.ma.masked_invalid(matrix), cmap=diff_cmap,
                                       vmin=-span, vmax=span)
            else:
                image = ax.imshow(np.ma.masked_invalid(matrix), cmap=cmap, vmin=0, vmax=100)
            ax.set_title(f"{metric}: {source}")
            if any("\n" in t for t in ticks):  # packages: two short lines each
                ax.set_xticks(range(n), ticks)
            else:
                ax.set_xticks(range(n), ticks, rotation=30, ha="right", rotation_mode="anchor")
            ax.set_yticks(range(n), ticks)
            ax.set_xlabel("tested on (queries)")
            if c == 0:
                ax.set_ylabel("trained on / database")
            for i in range(n):
                for j in range(n):
                    value = matrix[i, j]
                    if source.endswith(DIFFERENCE_SUFFIX):
                        text = "n/a" if np.isnan(value) else f"{value:+.1f}"
                        colour = "black" if np.isnan(value) or abs(value) < 0.6 * span else "white"
                    else:
                        text = "n/a" if np.isnan(value) else f"{value:.1f}"
                        colour = "black" if np.isnan(value) or value >= 55 else "white"
                    ax.text(j, i, text, ha="center", va="center", color=colour, fontsize=9)
    recall_axes = [axes[r][c] for r, (source, _) in enumerate(rows)
                   if not source.endswith(DIFFERENCE_SUFFIX) for c in range(2)]
    bar = fig.colorbar(image, ax=recall_axes, shrink=0.85, aspect=30)
    bar.set_label("Recall (%)")
    if diff_image is not None:
        diff_rows = [(r, source) for r, (source, _) in enumerate(rows)
                     if source.endswith(DIFFERENCE_SUFFIX)]
        bar = fig.colorbar(diff_image, ax=[axes[r][c] for r, _ in diff_rows for c in range(2)],
                           shrink=0.85, aspect=15)
        bar.set_label(f"{diff_rows[0][1]} (points)")
    fig.suptitle(title)
    return fig


# ---- Recall@N curves ----------------------------------------------------------------------------
SAME_SEASON = "same season (trained and tested on one group)"
CROSS_SEASON = "cross-season (tested on another group)"


def season_splits(entry: Entry) -> dict[str, tuple[str, ...]]:
    """The split labels of a seasonal record, same-season ('a->a') and cross-season ('a->b')."""
    labels = [s["label"] for s in entry.record["splits"]]
    same = tuple(l for l in labels if l.partition("->")[0] == l.partition("->")[2])
    return {SAME_SEASON: same, CROSS_SEASON: tuple(l for l in labels if l not in same)}


def _curve_panel(ax, entries: Sequence[Entry], split=None, splits_of=None) -> None:
    n = np.arange(1, MAX_N + 1)
    for entry in entries:
        est = estimate(entry.record, splits_of(entry)[split] if splits_of else split)
        if est is None:
            continue
        style = method_style(entry.spec)
        ax.plot(n, est.recall_at, markersize=3.5, linewidth=1.6, label=describe(entry),
                markevery=[0, 4, 9, 14, 19, 24], **style.line())
    ax.set_xlim(1, MAX_N)
    ax.set_ylim(0, 100)
    ax.set_xticks([1, 5, 10, 15, 20, 25])
    ax.set_xlabel("N (retrieved database scans)")
    ax.grid(True, color="#e0e0e0", linewidth=0.6)


def recall_curves(title: str, entries: Sequence[Entry]):
    fig = _figure(7.5, 4.8)
    ax = fig.subplots()
    _curve_panel(ax, entries)
    ax.set_ylabel("Recall@N (%)")
    ax.set_title(title)
    ax.legend(loc="lower right", frameon=True)
    return fig


def seasonal_curves(title: str, entries: Sequence[Entry]):
    """Two panels: the same-season cells of the matrix, and the cross-season ones."""
    fig = _figure(11, 4.8)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, split in zip(axes, (SAME_SEASON, CROSS_SEASON)):
        _curve_panel(ax, entries, split, season_splits)
        ax.set_title(split[:1].upper() + split[1:])
    axes[0].set_ylabel("Recall@N (%)")
    axes[1].legend(loc="lower right", frameon=True)
    fig.suptitle(title)
    return fig


# ---- twin against paper -------------------------------------------------------------------------
@dataclass(frozen=True)
class Pair:
    """One cell with both numbers."""

    dataset: str
    method: str
    metric: str  # "r1pct" or "r1"
    twin: float
    paper: float


def twin_vs_paper(pairs: Sequence[Pair]):
    """Twin against paper, one panel per metric, the diagonal drawn: a marker per method, a colour
    per dataset; above the diagonal the twin is easier."""
    from matplotlib.lines import Line2D

    fig = _figure(11, 4.7)
    axes = fig.subplots(1, 2)
    for ax, (metric, name) in zip(axes, (("r1pct", "Recall@1%"), ("r1", "Recall@1"))):
        ax.plot([0, 100], [0, 100], color="#555555", linewidth=1, linestyle=":", zorder=1)
        for p in (p for p in pairs if p.metric == metric):
            ax.scatter([p.paper], [p.twin], marker=method_style(p.method).marker, s=46,
                       color=dataset_colour(p.dataset), edgecolors="black", linewidths=0.4,
                       zorder=3)
        ax.set_xlim(0, 100)
        ax.set_ylim(0, 100)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{name}, paper (%)")
        ax.set_ylabel(f"{name}, twin (%)")
        ax.set_title(f"{name}: above the diagonal, the twin is easier")
        ax.grid(True, color="#e8e8e8", linewidth=0.6)
    methods = sorted({p.method for p in pairs})
    datasets = sorted({p.dataset for p in pairs})
    handles = [Line2D([], [], linestyle="", marker=method_style(m).marker, color="#444444",
                      markersize=7, label=m) for m in methods]
    handles += [Line2D([], [], linestyle="", marker="o", color=dataset_colour(d), markersize=8,
                       label=d) for d in datasets]
    fig.legend(handles=handles, loc="outside right center", frameon=False)
    return fig


# ---- latency ------------------------------------------------------------------------------------
def latency(runs: Sequence[LatencyRun]):
    fig = _figure(7.5, 4.8)
    ax = fig.subplots()
    lines: dict[tuple[str, str, str, str], list[tuple[int, float]]] = {}
    for run in runs:
        for row in run.rows:
            key = (row["method"], str(row.get("device", "-")), str(row.get("input", "-")), run.source)
            lines.setdefault(key, []).append((row["points"], float(row["median_ms"])))
    sources = {key[3] for key in lines}
    sizes: set[int] = set()
    values: list[float] = []
    for i, (key, points) in enumerate(sorted(lines.items())):
        method, device, kind, source = key
        points.sort()
        xs, ys = zip(*points)
        sizes.update(xs)
        values.extend(ys)
        label = f"{method} ({device_label(device)}, {kind} input)" + (
            f" [{source}]" if len(sources) > 1 else "")
        style = method_style(method)
        ax.plot(xs, ys, markersize=4, linewidth=1.6, label=label, **style.line())
    for ref in paper.latency():
        ax.plot([ref.points_from, ref.points_to], [ref.ms, ref.ms], color="black", linewidth=2.5,
                linestyle="--", label=f"paper: {ref.method}, {ref.device} (about {ref.ms:g} ms)")
        sizes.update((ref.points_from, ref.points_to))
        values.append(ref.ms)
    ax.set_xscale("log", base=2)
    ticks = sorted(sizes)
    ax.set_xticks(ticks, [f"{t:,}" for t in ticks], rotation=30, ha="right", rotation_mode="anchor")
    ax.minorticks_off()
    if values and max(values) / max(min(values), 1e-9) > 20:
        from matplotlib.ticker import FuncFormatter

        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    else:
        ax.set_ylim(bottom=0)
    ax.set_xlabel("points per cloud")
    ax.set_ylabel("median time per cloud (ms)")
    devices = sorted({device_label(key[1]) for key in lines})
    ax.set_title("Embedding latency per cloud" + (f", {devices[0]}" if len(devices) == 1 else ""))
    ax.grid(True, which="major", color="#e0e0e0", linewidth=0.6)
    ax.legend(loc="best", frameon=True)
    return fig
