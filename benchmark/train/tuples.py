"""Training tuples of a Split: which training scans are positives and non-negatives of each other.

A scan's positives are the other training scans closer than the positive radius (easting /
northing), its non-negatives those closer than the non-negative radius (itself included); every
other scan is a negative. TEMPO-VINE uses 7 / 15 m, BLT 5 / 12 m (the split's `tuple_radii`).
Neighbours come from a KD-tree.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.neighbors import KDTree

from vinebench.errors import VinebenchError
from vinebench.protocols.base import RUN_COLUMNS


class NoPositivesError(VinebenchError):
    """A training split in which no scan has a positive."""


@dataclass(frozen=True, eq=False)
class TrainingSet:
    """The training scans of one split and their tuples; item i is the i-th training scan.

    `store_rows` index the store's table (for store.cloud), `positives[i]` and `non_negatives[i]`
    are sorted item indices.
    """

    label: str
    dataset: str
    scan_ids: np.ndarray
    store_rows: np.ndarray
    shas: np.ndarray
    xy: np.ndarray
    radii: tuple[float, float]
    positives: tuple[np.ndarray, ...]
    non_negatives: tuple[np.ndarray, ...]
    runs: np.ndarray | None = None   # each scan's run label (not hashed: the scans decide the model)
    positive_radius: float = 5.0     # the split's evaluation radius, for a validation slice

    def subset(self, items: np.ndarray) -> TrainingSet:
        """The training set of the items `items` alone (their tuples recomputed among them)."""
        items = np.asarray(items, dtype=np.int64)
        xy = self.xy[items]
        pos_r, non_neg_r = self.radii
        return TrainingSet(
            label=self.label, dataset=self.dataset, scan_ids=self.scan_ids[items],
            store_rows=self.store_rows[items], shas=self.shas[items], xy=xy, radii=self.radii,
            positives=neighbours(xy, pos_r, include_self=False),
            non_negatives=neighbours(xy, non_neg_r, include_self=True),
            runs=None if self.runs is None else self.runs[items],
            positive_radius=self.positive_radius)

    def __len__(self) -> int:
        return len(self.scan_ids)

    def masks(self, items: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positives, negatives) boolean (m, m) masks of a batch of items (repeats allowed: an item
        and its repeat are neither)."""
        items = np.asarray(items, dtype=np.int64)
        m = len(items)
        pos = np.zeros((m, m), dtype=bool)
        non_neg = np.zeros((m, m), dtype=bool)
        for r, item in enumerate(items):
            pos[r] = np.isin(items, self.positives[item])
            non_neg[r] = np.isin(items, self.non_negatives[item])
        same = items[:, None] == items[None, :]
        pos &= ~same
        return pos, ~(non_neg | same)

    def hash(self) -> str:
        """Hash of what the model learns from: each training scan's content hash and position, in
        order, the tuple radii and the dataset."""
        h = hashlib.sha256()
        h.update(json.dumps({"dataset": self.dataset, "radii": list(self.radii)}, allow_nan=False).encode())
        for sha, (e, n) in zip(self.shas, self.xy):
            h.update(f"{sha}:{float(e)!r}:{float(n)!r};".encode())
        return h.hexdigest()[:32]

    def describe(self) -> dict:
        counts = np.array([len(p) for p in self.positives])
        return {"label": self.label, "dataset": self.dataset, "hash": self.hash(),
                "scans": len(self), "radii": list(self.radii),
                "positives_per_scan": float(counts.mean()) if len(counts) else 0.0,
                "scans_without_positives": int((counts == 0).sum())}


def neighbours(xy: np.ndarray, radius: float, include_self: bool) -> tuple[np.ndarray, ...]:
    """Sorted indices of the points strictly closer than `radius` to each point."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return ()
    centred = xy - xy.mean(axis=0)  # UTM values are large
    tree = KDTree(centred)
    found, dist = tree.query_radius(centred, r=radius, return_distance=True)
    out = []
    for i, (idx, d) in enumerate(zip(found, dist)):
        idx = idx[d < radius]
        if not include_self:
            idx = idx[idx != i]
        out.append(np.sort(idx).astype(np.int64))
    return tuple(out)


def training_set(store, table: pd.DataFrame, split, where: str = "") -> TrainingSet:
    """The TrainingSet of `split`, whose `train` rows index `table` (a protocol's selection of the
    store's table). No positive pair at all is a NoPositivesError naming the split."""
    rows = np.asarray(split.train, dtype=np.int64)
    if len(rows) == 0:
        raise NoPositivesError(f"split {split.label!r}{where} has no training scans: pick a "
                               "protocol whose cells train on something")
    sub = table.iloc[rows]
    ids = sub["scan_id"].to_numpy()
    position = {sid: i for i, sid in enumerate(store.table["scan_id"])}
    store_rows = np.array([position[sid] for sid in ids], dtype=np.int64)
    xy = sub[["easting", "northing"]].to_numpy(np.float64)
    pos_r, non_neg_r = (float(r) for r in split.tuple_radii)
    positives = neighbours(xy, pos_r, include_self=False)
    if not any(len(p) for p in positives):
        raise NoPositivesError(
            f"split {split.label!r}{where}: none of its {len(rows)} training scans has another "
            f"within the positive radius {pos_r:g} m, so there is nothing to learn from; use data "
            "with revisited places (e.g. a denser --preset)")
    return TrainingSet(
        label=split.label, dataset=str(store.dataset), scan_ids=ids, store_rows=store_rows,
        shas=sub["sha"].to_numpy(), xy=xy, radii=(pos_r, non_neg_r), positives=positives,
        non_negatives=neighbours(xy, non_neg_r, include_self=True),
        runs=np.array(["/".join(str(v) for v in key) for key in
                       sub[RUN_COLUMNS].itertuples(index=False, name=None)], dtype=object),
        positive_radius=float(split.positive_radius))
