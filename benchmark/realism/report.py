"""`vinebench data realism`: one store's realism statistics as a JSON document and as tables.

The document (`realism_document`) holds, for the first campaign of each month the store holds,
the scan statistics per sensor and section (vinebench.realism.statistics) and, for a synthetic twin of
this generator version, the gap fractions of its scene (vinebench.synth.realism).
"""

from __future__ import annotations

import calendar

from vinebench.realism.statistics import (
    SYNTH_ROW_BEARING, GridSpec, definitions, first_campaigns, planned_scans, scan_statistics,
)
from vinebench.progress import progress_bar


def _source(store) -> dict | None:
    src = store.meta.get("source") or {}
    if not store.synthetic:
        return None
    return {k: src.get(k) for k in ("generator", "version", "dataset", "preset", "seed")}


def row_bearing_of(store, row_bearing: float | None, all_scans: bool) -> float | None:
    """The row axis scans are selected along: none with `all_scans`; a twin's own rows; else the
    bearing the user gave (None: every scan)."""
    if all_scans:
        return None
    if store.synthetic:
        return SYNTH_ROW_BEARING
    return row_bearing


def realism_document(store, *, every: int = 2, max_scans: int | None = None,
                     row_bearing: float | None = None, all_scans: bool = False,
                     scans_only: bool = False, quiet: bool = False) -> dict:
    """The realism statistics of `store` (a DatasetStore), as the module doc says."""
    scene = store.synthetic and not scans_only
    src = None
    if scene:
        from vinebench.synth.realism import check_twin

        src = check_twin(store.meta, store.root)  # refuse before any work
    bearing = row_bearing_of(store, row_bearing, all_scans)
    grid = GridSpec.of_method()
    n = planned_scans(store, row_bearing=bearing, every=every, max_scans=max_scans)
    with progress_bar(n, f"realism of {store.dataset} scans", quiet) as advance:
        groups = scan_statistics(store, row_bearing=bearing, every=every, max_scans=max_scans,
                                 grid=grid, progress=advance)
    months = []
    campaigns = sorted(first_campaigns(store.table).items())
    with progress_bar(len(campaigns) if scene else 0, f"gap fractions of the {store.dataset} "
                      "scenes", quiet or not scene, unit="campaign") as advance:
        for month, campaign in campaigns:
            entry = {"month": month, "campaign": campaign,
                     "scans": [g for g in groups if g["month"] == month]}
            if scene:
                from vinebench.synth.realism import campaign_index, campaign_realism

                index = campaign_index(src["dataset"], int(src["seed"]), campaign)
                entry["scene"] = campaign_realism(src["dataset"], index, int(src["seed"]))
                advance(1)
            months.append(entry)
    return {"store": str(store.root), "dataset": store.dataset, "synthetic": store.synthetic,
            "source": _source(store), "fingerprint": store.fingerprint,
            "selection": {"row_bearing_deg": bearing, "every": int(every),
                          "max_scans": max_scans,
                          "campaigns": "the first of each month"},
            "definitions": definitions(grid), "scene_measured": bool(scene), "months": months}


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def realism_text(doc: dict) -> str:
    from tabulate import tabulate

    kind = "synthetic twin" if doc["synthetic"] else "real data"
    src = doc["source"]
    made = f" ({src['generator']} v{src['version']}, preset {src['preset']}, seed {src['seed']})" \
        if src else ""
    sel = doc["selection"]
    along = (f"scans heading within {doc['definitions']['heading_tolerance_deg']:g} degrees of the "
             f"row axis (bearing {sel['row_bearing_deg']:g})" if sel["row_bearing_deg"] is not None
             else "every scan (row axis unknown)")
    lines = [f"realism of {doc['store']}: {doc['dataset']}, {kind}{made}",
             f"first campaign of each month; {along}; one scan in {sel['every']} of each run"
             + (f", at most {sel['max_scans']} per group" if sel["max_scans"] else ""), ""]
    edges = doc["definitions"]["range_edges_m"]
    rows = []
    for m in doc["months"]:
        for g in m["scans"]:
            rp = g["returns_per_scan"]
            rows.append({
                "month": calendar.month_abbr[m["month"]], "campaign": m["campaign"],
                "sensor": g["sensor"], "section": g["section"],
                "scans": f"{g['scans_measured']}/{g['scans']}",
                "returns p50 [p10-p90]": f"{rp['median']:.0f} [{rp['p10']:.0f}-{rp['p90']:.0f}]",
                "|y|>10m %": _pct(g["lateral_10m_share"]),
                ">10m off-axis %": _pct(g["far_off_axis_share"]),
                "SC bins %": _pct(g["bins_non_empty"]),
                "SC far bins %": _pct(g["far_off_axis_bins_non_empty"]),
                "ranges % (" + "/".join(f"{e:g}" for e in edges[1:]) + "/+)":
                    "/".join(_pct(v).split(".")[0] if v is not None else "-"
                             for v in g["range_histogram"].values()),
            })
    lines.append(tabulate(rows, headers="keys", disable_numparse=True))
    scenes = [m for m in doc["months"] if "scene" in m]
    if scenes:
        heights = scenes[0]["scene"]["heights_m"]
        table = []
        for k, h in enumerate(heights):
            row = {"height m": f"{h:g}"}
            for m in scenes:
                t = m["scene"]["trellis"]
                row[calendar.month_abbr[m["month"]]] = \
                    f"{t['through_1_wall'][k]:.2f} / {t['through_3_walls'][k]:.2f}"
            table.append(row)
        if "pergola_roof" in scenes[0]["scene"]:
            row = {"height m": "roof, up"}
            for m in scenes:
                roof = m["scene"]["pergola_roof"]["gap_fraction"]
                row[calendar.month_abbr[m["month"]]] = f"{roof:.2f}"
            table.append(row)
        lines += ["", "trellis gap fraction through 1 / 3 walls (level rays across the rows from "
                  "mid inter-row)" + (", and the pergola roof's (vertical rays)"
                                      if "pergola_roof" in scenes[0]["scene"] else ""),
                  tabulate(table, headers="keys", disable_numparse=True)]
    elif doc["synthetic"]:
        lines += ["", "gap fractions not measured (--scans-only)"]
    return "\n".join(lines)
