"""The row labels of a store (vinebench.data.rows), computed once and cached under the cache
folder, keyed by the store's fingerprint and LABEL_VERSION."""

from __future__ import annotations

import io
import json
import sys

import numpy as np

from vinebench.data.rows import LABEL_VERSION, RowLabels, SectionAxis, label_table
from vinebench.paths import cache_dir


def _cache_file(fingerprint: str):
    return cache_dir() / "rows" / f"{fingerprint}-v{LABEL_VERSION}.npz"


def _to_bytes(labels: RowLabels) -> bytes:
    meta = {"axes": [vars(a) | {"origin": list(a.origin)} for a in labels.axes],
            "unknown_runs": labels.unknown_runs}
    buf = io.BytesIO()
    np.savez_compressed(buf, scan_id=labels.scan_id.astype(str), place=labels.place,
                        inter_row=labels.inter_row, pass_index=labels.pass_index,
                        along=labels.along, lateral=labels.lateral, heading=labels.heading,
                        meta=np.array(json.dumps(meta, allow_nan=False)))
    return buf.getvalue()


def _from_file(path) -> RowLabels | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            axes = [SectionAxis(a["site"], a["section"], a["bearing"], tuple(a["origin"]),
                                list(a["inter_rows"]), a["sensor"]) for a in meta["axes"]]
            return RowLabels(z["scan_id"], z["place"], z["inter_row"], z["pass_index"], z["along"],
                             z["lateral"], z["heading"], axes, list(meta["unknown_runs"]))
    except (OSError, KeyError, ValueError):
        return None


def store_labels(store, warn=None) -> RowLabels:
    """The row labels of a DatasetStore's table, from the cache when its fingerprint's are there
    (a damaged or unwritable cache only costs the recomputation). Runs without a pass are named in
    one warning line (`warn`, default: stderr)."""
    from vinebench.atomic import atomic_write_bytes
    from vinebench.errors import FileSystemError

    path = _cache_file(store.fingerprint)
    labels = _from_file(path) if path.exists() else None
    if labels is None or len(labels.scan_id) != len(store.table):
        labels = label_table(store.table)
        try:
            atomic_write_bytes(path, _to_bytes(labels))
        except FileSystemError:
            pass
    if labels.unknown_runs:
        shown = ", ".join(labels.unknown_runs[:3]) + (" ..." if len(labels.unknown_runs) > 3 else "")
        line = (f"vinebench: warning: {store.root}: no pass found in {len(labels.unknown_runs)} "
                f"run(s) ({shown}): their scans' rows are unknown")
        (warn or (lambda m: print(m, file=sys.stderr)))(line)
    return labels
