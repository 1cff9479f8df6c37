"""A twin's trajectory-derived row labels (vinebench.data.rows) held against its own layout.

The truth of a scan comes from the generator's World: a scan whose position lies between two
neighbouring rows of a block and within both rows' length is in that inter-row; any other scan is
on the headland. Each estimated inter-row is matched to the true inter-row holding most of its
scans, one to one (most scans first), so that splitting or merging inter-rows counts as wrong.
"""

from __future__ import annotations

import numpy as np

from vinebench.data.rows import HEADLAND, IN_ROW, RowLabels
from vinebench.synth.layout import world


def true_inter_rows(table, dataset: str, seed: int = 0) -> np.ndarray:
    """Per scan, a unique id of the true inter-row it lies in, or -1 on the headland."""
    w = world(dataset, seed)
    x, y = w.to_local(table["easting"].to_numpy(float), table["northing"].to_numpy(float))
    truth = np.full(len(table), -1, np.int64)
    for b, (name, block) in enumerate(sorted(w.blocks.items())):
        lo = np.maximum(block.y0[:-1], block.y0[1:])
        hi = np.minimum(block.y1[:-1], block.y1[1:])
        i = np.searchsorted(block.x, x) - 1
        ok = (i >= 0) & (i < len(block.x) - 1)
        j = np.clip(i, 0, len(lo) - 1)
        inside = ok & (x > block.x[j]) & (x < block.x[j + 1]) & (y >= lo[j]) & (y <= hi[j])
        truth[inside] = 1000 * b + j[inside]
    return truth


def check(table, labels: RowLabels, dataset: str, seed: int = 0) -> dict:
    """`in_row_correct_pct`: of the scans truly in an inter-row, the share labelled in_row with
    the estimated inter-row matched to theirs (one to one, per sensor: each sensor's scans are
    labelled from its own runs); `headland_correct_pct`: of the scans truly on the headland, the
    share labelled headland; with the counts."""
    truth = true_inter_rows(table, dataset, seed)
    sensor = np.unique(table["sensor"].astype(str).to_numpy(), return_inverse=True)[1]
    truth = np.where(truth >= 0, truth + sensor * (int(truth.max()) + 1), truth)
    est = np.where(labels.place == IN_ROW, labels.inter_row, -1)
    pairs, counts = np.unique(np.c_[est, truth][(est >= 0) & (truth >= 0)], axis=0,
                              return_counts=True)
    matched: dict[int, int] = {}
    used: set[int] = set()
    for k in np.argsort(-counts, kind="stable"):
        e, t = map(int, pairs[k])
        if e not in matched and t not in used:
            matched[e] = t
            used.add(t)
    mapped = np.array([matched.get(int(e), -2) for e in est])
    in_row = truth >= 0
    head = ~in_row
    return {"scans": int(len(table)), "in_row_scans": int(in_row.sum()),
            "headland_scans": int(head.sum()),
            "in_row_correct_pct": _pct(np.sum(mapped[in_row] == truth[in_row]), in_row.sum()),
            "headland_correct_pct": _pct(np.sum(labels.place[head] == HEADLAND), head.sum()),
            "true_inter_rows": int(len(np.unique(truth[in_row]))),
            "estimated_inter_rows": int(len(np.unique(est[est >= 0])))}


def _pct(k, n) -> float | None:
    return round(100.0 * float(k) / float(n), 2) if n else None
