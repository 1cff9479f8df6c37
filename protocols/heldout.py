"""run2-held-out: a campaign's run2 is the query set; its other runs (run1, and run3 from June)
form the database. Training uses those other runs of the training campaign, so a model trained on
February can be tested on the run2 of any campaign."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, TYPE_CHECKING

import numpy as np

from vinebench.errors import DataError
from vinebench.protocols.base import EvalPair, Protocol, Split
from vinebench.protocols.selection import campaign_rows

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True, kw_only=True)
class RunHeldOutProtocol(Protocol):
    train_campaign: str = "february"
    test_campaigns: tuple[str, ...] = ("february",)
    query_run: str = "run2"
    section: str = "trellis"

    kind: ClassVar[str] = "run_held_out"

    def _splits(self, table: pd.DataFrame) -> list[Split]:
        in_section = table["section"].to_numpy() == self.section
        held_out = table["run"].to_numpy() == self.query_run
        sub = table[in_section]
        positions = np.flatnonzero(in_section)

        def rows_of(spec: str) -> np.ndarray:
            return positions[campaign_rows(sub, (spec,), f"{self.name}/{spec}")]

        train = rows_of(self.train_campaign)
        train = train[~held_out[train]]
        if len(train) == 0:
            raise DataError(f"cell {self.name}/{self.train_campaign}: no {self.section} scans outside "
                            f"{self.query_run} to train on")
        splits = []
        for spec in self.test_campaigns:
            rows = rows_of(spec)
            queries, database = rows[held_out[rows]], rows[~held_out[rows]]
            if len(queries) == 0 or len(database) == 0:
                missing = f"no {self.query_run}" if len(queries) == 0 else f"no run besides {self.query_run}"
                raise DataError(f"cell {self.name}/{spec}: the {self.section} scans of that campaign "
                                f"have {missing}")
            splits.append(Split(spec, train, (EvalPair(f"{spec}: others <- {self.query_run}",
                                                       database, queries),),
                                self.positive_radius, self.radii))
        return splits
