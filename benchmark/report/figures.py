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

if TYPE_CHECKING:
    from matplotlib.figure import Figure as MplFigure

DPI = 150
MAX_N = 25
CMAP = "viridis"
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
    return f"{entry.spec} {entry.ref} ({data}{recipe})"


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


def heatmap(title: str, rows: list[tuple[str, list[tuple[str, np.ndarray]]]],
            groups: Sequence[tuple[str, Sequence[str]]]):
    """One row of panels per source (ours, the paper), a shared 0-100 colour scale, values in
    the cells, grey where a value is missing."""
    from matplotlib import colormaps

    cmap = colormaps[CMAP].with_extremes(bad=MISSING_COLOUR)
    n = len(groups)
    side = 0.62 * n + 1.9
    fig = _figure(2 * side + 1.2, side * len(rows) + 0.8)
    axes = fig.subplots(len(rows), 2, squeeze=False)
    ticks = [group_name(label, members) for label, members in groups]
    image = None
    for r, (source, panels) in enumerate(rows):
        for c, (metric, matrix) in enumerate(panels):
            ax = axes[r][c]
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
                    text = "n/a" if np.isnan(value) else f"{value:.1f}"
                    colour = "black" if np.isnan(value) or value >= 55 else "white"
                    ax.text(j, i, text, ha="center", va="center", color=colour, fontsize=9)
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.85, aspect=30)
    bar.set_label("Recall (%)")
    fig.suptitle(title)
    return fig


# ---- Recall@N curves ----------------------------------------------------------------------------
def recall_curves(title: str, entries: Sequence[Entry]):
    fig = _figure(7.5, 4.8)
    ax = fig.subplots()
    styles = ["-", "--", "-.", ":"]
    n = np.arange(1, MAX_N + 1)
    for i, entry in enumerate(entries):
        est = estimate(entry.record)
        if est is None:
            continue
        ax.plot(n, est.recall_at, linestyle=styles[(i // 10) % len(styles)], marker="o",
                markersize=3, linewidth=1.6, color=f"C{i % 10}", label=describe(entry))
    ax.set_xlim(1, MAX_N)
    ax.set_ylim(0, 100)
    ax.set_xticks([1, 5, 10, 15, 20, 25])
    ax.set_xlabel("N (retrieved database scans)")
    ax.set_ylabel("Recall@N (%)")
    ax.set_title(title)
    ax.grid(True, color="#e0e0e0", linewidth=0.6)
    ax.legend(loc="lower right", frameon=True)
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
        label = f"{method} ({device}, {kind} input)" + (f" [{source}]" if len(sources) > 1 else "")
        ax.plot(xs, ys, marker="o", markersize=4, linewidth=1.6, color=f"C{i % 10}", label=label)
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
    ax.set_title("Embedding latency versus cloud size (vinebench bench latency)")
    ax.grid(True, which="major", color="#e0e0e0", linewidth=0.6)
    ax.legend(loc="best", frameon=True)
    return fig
