"""What `vinebench data rows` prints of a store's row labels (vinebench.data.rows): per section its
row bearing and inter-rows, per run its passes and shares of headland and unknown scans."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vinebench.data.rows import HEADLAND, IN_ROW, LABEL_VERSION, UNKNOWN, RowLabels, runs_of


def summary(table: pd.DataFrame, labels: RowLabels) -> dict:
    """Per section its row bearing and inter-rows; per run its passes, inter-rows, headland and
    unknown shares (percent of its scans)."""
    names = labels.inter_row_names()
    sections = [{"site": a.site, "section": a.section, "sensor": a.sensor,
                 "row_bearing_deg": round(a.bearing, 2), "inter_rows": len(a.inter_rows)}
                for a in labels.axes]
    runs = []
    for key, rows in runs_of(table):
        place = labels.place[rows]
        ids = sorted(set(labels.inter_row[rows][place == IN_ROW].tolist()))
        passes = labels.pass_index[rows]
        runs.append({"run": "/".join(map(str, key)), "scans": int(len(rows)),
                     "passes": int(len(set(passes[passes >= 0].tolist()))),
                     "inter_rows": [names[i] for i in ids],
                     "headland_pct": round(100.0 * float(np.mean(place == HEADLAND)), 2),
                     "unknown_pct": round(100.0 * float(np.mean(place == UNKNOWN)), 2)})
    return {"label_version": LABEL_VERSION, "sections": sections, "runs": runs,
            "unknown_runs": labels.unknown_runs}


def summary_text(doc: dict) -> str:
    from tabulate import tabulate

    head = "\n".join(f"{s['site']}/{s['section']} ({s['sensor']}): rows at "
                     f"{s['row_bearing_deg']:.1f} deg, {s['inter_rows']} inter-rows"
                     for s in doc["sections"])
    rows = [{"run": r["run"], "scans": r["scans"], "passes": r["passes"],
             "inter-rows": len(r["inter_rows"]), "headland %": r["headland_pct"],
             "unknown %": r["unknown_pct"]} for r in doc["runs"]]
    return head + "\n" + tabulate(rows, headers="keys", floatfmt=".1f")
