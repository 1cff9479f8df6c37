"""Protocol and Split: the types every split family produces."""

from __future__ import annotations

from abc import ABC, abstractmethod
import json
from dataclasses import asdict, dataclass
from typing import ClassVar, TYPE_CHECKING

import numpy as np

from vinebench.errors import DataError, VinebenchError
from vinebench.hashing import config_hash
from vinebench.sites import TUPLE_RADII

if TYPE_CHECKING:
    import pandas as pd

POSITIVE_RADIUS = 5.0
RUN_COLUMNS = ["site", "section", "campaign", "run", "sensor"]


@dataclass(frozen=True, eq=False)
class EvalPair:
    """Queries searched in one database. Both are row positions in the protocol's scan table."""

    label: str
    database: np.ndarray
    queries: np.ndarray


@dataclass(frozen=True, eq=False)
class Split:
    """One cell of a protocol: training scans, evaluation pairs and the radii that go with them."""

    label: str
    train: np.ndarray
    pairs: tuple[EvalPair, ...]
    positive_radius: float = POSITIVE_RADIUS
    tuple_radii: tuple[float, float] = (7.0, 15.0)

    def __post_init__(self) -> None:
        if not self.pairs:
            raise VinebenchError(f"split {self.label!r} has no evaluation pair")
        for pair in self.pairs:
            if len(pair.database) == 0 or len(pair.queries) == 0:
                which = "database" if len(pair.database) == 0 else "query set"
                raise VinebenchError(f"split {self.label!r}, pair {pair.label!r}: the {which} is empty")


@dataclass(frozen=True, kw_only=True)
class Protocol(ABC):
    """A named way to split one dataset's scans (of one sensor) into Splits."""

    name: str
    dataset: str
    sensor: str | None
    description: str
    positive_radius: float = POSITIVE_RADIUS
    tuple_radii: tuple[float, float] | None = None

    kind: ClassVar[str] = "protocol"

    @abstractmethod
    def _splits(self, table: pd.DataFrame) -> list[Split]:
        """Splits of a table already restricted to this protocol's dataset and sensor."""

    def select(self, table: pd.DataFrame) -> pd.DataFrame:
        """The rows of `table` this protocol uses, renumbered from 0."""
        sel = table[table["dataset"] == self.dataset]
        if self.sensor is not None:
            sel = sel[sel["sensor"] == self.sensor]
        if sel.empty:
            have = sorted(set(zip(table["dataset"], table["sensor"])))
            raise DataError(
                f"protocol {self.name!r} needs {self.dataset} scans"
                + (f" from the {self.sensor} sensor" if self.sensor else "")
                + f"; the data holds {', '.join(f'{d}/{s}' for d, s in have) or 'nothing'}: "
                "pass --data with such a store")
        return sel.reset_index(drop=True)

    def splits(self, table: pd.DataFrame) -> list[Split]:
        """The splits of `table`, which must already be `select(table)`."""
        return self._splits(table)

    @property
    def radii(self) -> tuple[float, float]:
        return self.tuple_radii or TUPLE_RADII.get(self.dataset, (7.0, 15.0))

    def config(self) -> dict:
        """Everything that decides the splits, as JSON-able data."""
        return json.loads(json.dumps({k: v for k, v in asdict(self).items() if k != "description"}, allow_nan=False))

    def hash(self) -> str:
        return config_hash({"class": type(self).__name__, **self.config()})


def runs_of(table: pd.DataFrame) -> list[tuple[str, np.ndarray]]:
    """(label, row positions) of each run in the table, in a stable order."""
    out = []
    for key, rows in table.groupby(RUN_COLUMNS, sort=True).indices.items():
        out.append(("/".join(str(k) for k in key), np.sort(rows)))
    return out
