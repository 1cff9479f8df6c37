"""One-in-one-out and seasonal splits: alternate sampled scans of each run train (and form the
database) or test (and are the queries).

One-in-one-out makes one cell per campaign. Seasonal protocols make a matrix over groups of
campaigns (single months, or packages of months): the cell (A, B) trains on and searches in A's
training half, with B's test half as queries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, TYPE_CHECKING

import numpy as np

from vinebench.protocols.base import EvalPair, Protocol, Split
from vinebench.protocols.selection import alternate_halves, campaign_rows

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True, kw_only=True)
class OneInOneOutProtocol(Protocol):
    kind: ClassVar[str] = "one_in_one_out"

    def _splits(self, table: pd.DataFrame) -> list[Split]:
        order = table.groupby("campaign")["date"].min().sort_values(kind="stable").index
        splits = []
        for campaign in order:
            rows = np.flatnonzero(table["campaign"].to_numpy() == campaign)
            train, test = alternate_halves(table, rows)
            splits.append(Split(campaign, train, (EvalPair(f"{campaign}: even <- odd", train, test),),
                                self.positive_radius, self.radii))
        return splits


@dataclass(frozen=True, kw_only=True)
class SeasonalProtocol(Protocol):
    groups: tuple[tuple[str, tuple[str, ...]], ...]

    kind: ClassVar[str] = "seasonal"

    def _splits(self, table: pd.DataFrame) -> list[Split]:
        halves = {}
        for label, specs in self.groups:
            halves[label] = alternate_halves(table, campaign_rows(table, specs, f"{self.name}/{label}"))
        splits = []
        for train_label, _ in self.groups:
            train = halves[train_label][0]
            for test_label, _ in self.groups:
                queries = halves[test_label][1]
                cell = f"{train_label}->{test_label}"
                splits.append(Split(cell, train, (EvalPair(cell, train, queries),),
                                    self.positive_radius, self.radii))
        return splits
