"""The report's vineyard part, per zone protocol: the top-1 outcome shares beside Recall@1 (table
and stacked bars per method), loop-closure scores and precision-recall curves, the positive-radius
sweep, the strata, and a failure map (each query over the site, coloured by its top-1 outcome,
the test zones drawn) where the record's store is there to place the queries.

Everything comes from the records (vinebench.eval.vineyard's fields and sidecar detail) and, for
the map, the store the record names when its fingerprint is the record's; records made before
these scores existed are listed as such, with no numbers.
"""

from __future__ import annotations

import textwrap

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vinebench.eval.outcomes import CLASSES, RADII
from vinebench.report.figures import Figure, _figure, describe, draw
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.style import method_style, protocol_title
from vinebench.report.table import Column, Table

OUTCOME_COLOURS = {"correct": "#1a9850", "adjacent_row": "#fdae61", "same_row_far": "#74add1",
                   "far": "#d73027"}
OLDER = "recorded before the vineyard scores (rerun it to add them)"
STRATA = (("direction", "same"), ("direction", "reverse"), ("place", "in_row"),
          ("place", "headland"), ("campaign", "same"), ("campaign", "cross"))


def zone_entries(inputs: Inputs) -> dict[str, list[Entry]]:
    """The entries of each zone protocol, by protocol name, in name order."""
    out: dict[str, list[Entry]] = {}
    for entry in inputs.entries:
        if entry.family == "zones":
            out.setdefault(entry.protocol, []).append(entry)
    return dict(sorted(out.items()))


def _has_scores(entry: Entry) -> bool:
    return entry.record.get("top1_outcomes") is not None


def tables(inputs: Inputs) -> list[Table]:
    """Per zone protocol the outcome table, and the radius and strata tables where a record has
    the scores."""
    out = []
    for protocol, entries in zone_entries(inputs).items():
        out.append(_outcomes(protocol, entries))
        if any(_has_scores(e) for e in entries):
            out += [_radius(protocol, entries), _strata(protocol, entries)]
    return out


def _outcomes(protocol: str, entries: Sequence[Entry]) -> Table:
    cols = [Column("record", "record"), Column("method", "method"), Column("r1", "R@1", "number"),
            *[Column(c, c.replace("_", " "), "number") for c in CLASSES],
            Column("row_r1", "row R@1", "number"), Column("f1max", "F1max", "number"),
            Column("pr_auc", "PR AUC", "number"), Column("r100p", "R@100%P", "number"),
            Column("mrr", "MRR", "number"), Column("mrr_found", "MRR found", "number"),
            Column("headland", "headland queries", "count"), Column("notes", "notes")]
    table = Table(f"vineyard-outcomes-{protocol}", f"Top-1 outcomes, {protocol_title(protocol)}", cols, notes=[
        "correct: within the positive radius and in the query's inter-row; adjacent row: within "
        "the radius, another inter-row; same row far: the query's inter-row beyond the radius; "
        "far: neither (percent of the evaluated queries, so correct + adjacent row = R@1 and "
        "correct = row R@1). Headland queries count by the radius alone.",
        "F1max, PR AUC and R@100%P (percent) over a threshold on the top-1 descriptor distance, "
        "every query taking part (the record's metrics_doc says exactly how).",
        "MRR counts a query whose first true match lies past the top 25 as 0; MRR found averages "
        "only the queries whose first true match lies in the top 25."])
    for entry in entries:
        rec = entry.record
        row = {"record": entry.ref, "method": entry.spec + entry.variant,
               "r1": rec["recall_at"][0] if rec.get("recall_at") else None,
               "mrr": rec.get("mrr"), "notes": ", ".join(entry.notes())}
        if _has_scores(entry):
            lc = rec.get("loop_closure") or {}
            row.update({c: rec["top1_outcomes"][c] for c in CLASSES})
            row.update({"row_r1": (rec.get("row_recall_at") or [None])[0],
                        "f1max": _pct(lc.get("f1max")), "pr_auc": _pct(lc.get("pr_auc")),
                        "r100p": _pct(lc.get("recall_at_100_precision")),
                        "mrr_found": rec.get("mrr_found"),
                        "headland": (rec.get("row_queries") or {}).get("headland")})
        else:
            row["notes"] = ", ".join([*entry.notes(), OLDER])
        table.rows.append(row)
    return table


def _pct(v):
    return None if v is None else 100.0 * v


def _radius(protocol: str, entries: Sequence[Entry]) -> Table:
    cols = [Column("record", "record"), Column("method", "method")]
    for r in RADII:
        cols += [Column(f"r1_{r:g}", f"R@1 {r:g} m", "number"),
                 Column(f"row_{r:g}", f"row R@1 {r:g} m", "number")]
    table = Table(f"vineyard-radius-{protocol}", f"Recall@1 by positive radius, {protocol_title(protocol)}",
                  cols, notes=["From the same top-1 retrieval; at each radius a query counts when "
                               "a database scan lies within it."])
    for entry in entries:
        if not _has_scores(entry):
            continue
        row = {"record": entry.ref, "method": entry.spec + entry.variant}
        for r in RADII:
            cell = entry.record["radius_sweep"].get(f"{r:g}") or {}
            row[f"r1_{r:g}"], row[f"row_{r:g}"] = cell.get("recall_at_1"), cell.get("row_recall_at_1")
        table.rows.append(row)
    return table


def _strata(protocol: str, entries: Sequence[Entry]) -> Table:
    cols = [Column("record", "record"), Column("method", "method"), Column("stratum", "stratum"),
            Column("r1", "R@1", "number"), Column("r1pct", "R@1%", "number"),
            Column("row_r1", "row R@1", "number"), Column("queries", "queries", "count")]
    table = Table(f"vineyard-strata-{protocol}", f"Strata, {protocol_title(protocol)}", cols, notes=[
        "direction: the database run passed the query's place the same way (within 45 degrees) or "
        "the reverse way, read from the database scan nearest to the query; place: the query's "
        "row label; campaign: the nearest database scan's campaign against the query's; month gap: "
        "the months between them."])
    for entry in entries:
        strata = entry.record.get("strata")
        if not strata:
            continue
        gaps = sorted(strata.get("month_gap") or {}, key=int)
        for group, key in (*STRATA, *(("month_gap", g) for g in gaps)):
            cell = (strata.get(group) or {}).get(key) or {}
            table.rows.append({"record": entry.ref, "method": entry.spec + entry.variant,
                               "stratum": f"{group.replace('_', ' ')} {key.replace('_', ' ')}",
                               "r1": cell.get("recall_at_1"), "r1pct": cell.get("recall_at_1pct"),
                               "row_r1": cell.get("row_recall_at_1"), "queries": cell.get("queries")})
    return table


def figures(inputs: Inputs) -> dict[str, list[Figure]]:
    """Each zone protocol's figures, keyed by the table they go under."""
    out: dict[str, list[Figure]] = {}
    for protocol, entries in zone_entries(inputs).items():
        scored = [e for e in entries if _has_scores(e)]
        if not scored:
            continue
        name = protocol_title(protocol)
        group = out.setdefault(f"vineyard-outcomes-{protocol}", [])
        title = f"Top-1 outcomes, {name}"
        group.append(Figure(f"outcomes-{protocol}", title, draw(outcome_bars, title, scored)))
        title = f"Loop closure: precision-recall, {name}"
        group.append(Figure(f"pr-{protocol}", title, draw(pr_curves, title, scored)))
        for entry in scored:
            where = failure_positions(entry)
            if where is not None:
                title = (f"Failure map of {describe(entry)}, {name}: each query scan's most "
                         "frequent top-1 outcome")
                group.append(Figure(f"failures-{protocol}-{entry.spec}-{entry.slug}", title,
                                    draw(failure_map, title, entry, *where)))
        title = f"Recall@1 by positive radius, {name}"
        out.setdefault(f"vineyard-radius-{protocol}", []).append(
            Figure(f"radius-{protocol}", title, draw(radius_sweep, title, scored)))
    return out


def outcome_bars(title: str, entries: Sequence[Entry]):
    fig = _figure(7.5, 0.45 * len(entries) + 1.6)
    ax = fig.subplots()
    left = np.zeros(len(entries))
    labels = [describe(e) for e in entries]
    for c in CLASSES:
        values = np.array([e.record["top1_outcomes"][c] for e in entries])
        ax.barh(range(len(entries)), values, left=left, color=OUTCOME_COLOURS[c],
                label=c.replace("_", " "))
        left += values
    ax.set_yticks(range(len(entries)), labels)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("share of evaluated queries (%)")
    ax.set_title(title)
    fig.legend(loc="outside lower center", ncol=len(CLASSES), frameon=False)
    return fig


def pr_curves(title: str, entries: Sequence[Entry]):
    fig = _figure(6.0, 4.8)
    ax = fig.subplots()
    for entry in entries:
        curve = entry.record.get("loop_closure_curve") or {}
        lc = entry.record.get("loop_closure") or {}
        if curve.get("recall"):
            look = method_style(entry.spec)
            ax.plot(curve["recall"], curve["precision"], color=look.colour,
                    linestyle=look.linestyle, linewidth=1.4,
                    label=f"{describe(entry)}: F1max {100 * lc.get('f1max', 0):.1f}")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    _finish(ax, title, "recall", "precision", "lower left")
    return fig


def radius_sweep(title: str, entries: Sequence[Entry]):
    fig = _figure(6.5, 4.4)
    ax = fig.subplots()
    radii = np.asarray(RADII)
    for entry in entries:
        sweep = entry.record["radius_sweep"]
        r1 = [sweep[f"{r:g}"]["recall_at_1"] for r in RADII]
        row = [sweep[f"{r:g}"]["row_recall_at_1"] for r in RADII]
        look = method_style(entry.spec)
        ax.plot(radii, [np.nan if v is None else v for v in r1], color=look.colour,
                marker=look.marker, linestyle="-", markersize=4, label=f"{describe(entry)} R@1")
        ax.plot(radii, [np.nan if v is None else v for v in row], color=look.colour,
                marker=look.marker, linestyle=":", markersize=4, markerfacecolor="none",
                label="row-aware")
    ax.set_xticks(radii, [f"{r:g}" for r in RADII])
    ax.set_ylim(0, 100)
    _finish(ax, title, "positive radius (m)", "Recall@1 (%)", "lower right")
    return fig


def _finish(ax, title: str, xlabel: str, ylabel: str, legend: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, color="#e0e0e0", linewidth=0.6)
    ax.legend(loc=legend, frameon=True, fontsize=7)


def failure_positions(entry: Entry) -> tuple[np.ndarray, np.ndarray, tuple] | None:
    """(positions, top-1 class codes, zone squares): one point per query scan of the record,
    placed from the store it names, with the outcome it had most often over the pairs it was
    queried in (a tie goes to the later class of CLASSES, a failure before a success); None when
    that store is not there or holds other data."""
    from vinebench.data.store import DatasetStore
    from vinebench.errors import VinebenchError
    from vinebench.paths import folder_of
    from vinebench.registry import protocol as get_protocol

    rec = entry.record
    root = folder_of(rec["dataset"].get("store"))
    if root is None or not (root / "store.json").is_file():
        return None
    try:
        proto = get_protocol(entry.protocol)
        store = DatasetStore.open(root, verify=False)
        if proto.sensor is not None:
            store = store.for_sensors([proto.sensor])
        if store.fingerprint != rec["dataset"]["fingerprint"]:
            return None
        table = proto.select(store.table)
        splits = proto.splits(table)
    except (VinebenchError, OSError):
        return None
    rows, codes = [], []
    for split, doc in zip(splits, rec["splits"]):
        for pair, kept in zip(split.pairs, doc["pairs"]):
            if "top1_class" not in kept or len(kept["top1_class"]) != len(pair.queries):
                return None
            positive = np.asarray(kept["positive"], bool)
            rows.append(np.asarray(pair.queries)[positive])
            codes.append(np.asarray(kept["top1_class"], np.int64)[positive])
    if not rows:
        return None
    scans, where = np.unique(np.concatenate(rows), return_inverse=True)
    counts = np.zeros((len(scans), len(CLASSES)), np.int64)
    np.add.at(counts, (where, np.concatenate(codes)), 1)
    worst_first = len(CLASSES) - 1 - counts[:, ::-1].argmax(axis=1)
    xy = table[["easting", "northing"]].to_numpy(np.float64)[scans]
    squares = tuple((c, proto.half_width) for c in proto.centres)
    return xy, worst_first, squares


def failure_map(title: str, entry: Entry, points: np.ndarray, codes: np.ndarray, squares):
    """Each evaluated query scan at its place, coloured by its outcome (failure_positions)."""
    from matplotlib.patches import Rectangle

    fig = _figure(6.5, 6.0)
    ax = fig.subplots()
    origin = points.min(axis=0)
    for code, name in enumerate(CLASSES):
        sel = codes == code
        ax.scatter(*(points[sel] - origin).T, s=4, color=OUTCOME_COLOURS[name],
                   label=f"{name.replace('_', ' ')} ({int(sel.sum())} scans)", linewidths=0)
    for (cx, cy), half in squares:
        ax.add_patch(Rectangle((cx - half - origin[0], cy - half - origin[1]), 2 * half, 2 * half,
                               fill=False, edgecolor="#444444", linewidth=1.0, linestyle="--"))
    ax.set_aspect("equal")
    ax.set_xlabel("easting (m, from the westmost query)")
    ax.set_ylabel("northing (m, from the southmost query)")
    ax.set_title(textwrap.fill(title, 70), fontsize=9)
    ax.legend(loc="best", markerscale=3, fontsize=7)
    return fig
