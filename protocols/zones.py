"""Zone-based split (PointNetVLAD convention).

Scans inside the test zones are the queries of their run; every run is a database holding all its
scans; the out-of-zone scans train. Pairs are (database run, query run) with the two runs different.
The code that produced the published numbers tests axis-aligned squares of half-width r around each
centre; circles of radius r are an option.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal, TYPE_CHECKING

import numpy as np

from vinebench.errors import DataError
from vinebench.protocols.base import EvalPair, Protocol, Split, runs_of

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True, kw_only=True)
class ZoneProtocol(Protocol):
    centres: tuple[tuple[float, float], ...]
    half_width: float
    shape: Literal["square", "circle"] = "square"

    kind: ClassVar[str] = "zones"

    def in_zone(self, easting: np.ndarray, northing: np.ndarray) -> np.ndarray:
        e = np.asarray(easting, dtype=np.float64)[:, None]
        n = np.asarray(northing, dtype=np.float64)[:, None]
        ce = np.array([c[0] for c in self.centres])[None, :]
        cn = np.array([c[1] for c in self.centres])[None, :]
        if self.shape == "square":
            inside = (np.abs(e - ce) < self.half_width) & (np.abs(n - cn) < self.half_width)
        else:
            inside = np.hypot(e - ce, n - cn) < self.half_width
        return inside.any(axis=1)

    def _splits(self, table: pd.DataFrame) -> list[Split]:
        test = self.in_zone(table["easting"].to_numpy(), table["northing"].to_numpy())
        runs = runs_of(table)
        query_sets = [(label, rows[test[rows]]) for label, rows in runs]
        pairs = tuple(
            EvalPair(f"{db_label} <- {q_label}", db_rows, q_rows)
            for db_label, db_rows in runs
            for q_label, q_rows in query_sets
            if q_label != db_label and len(q_rows) > 0
        )
        if not pairs:
            cause = ("no scan lies in a test zone" if not test.any()
                     else "only one run passes through the test zones")
            raise DataError(f"protocol {self.name!r}: {cause} ({len(runs)} runs, {int(test.sum())} "
                            f"in-zone scans); check that the data covers this protocol's site")
        return [Split(self.name, np.flatnonzero(~test), pairs, self.positive_radius, self.radii)]
