"""A cell's evaluation pairs as PointNetVLAD-style database and query sets.

The databases are the distinct databases of the cell's pairs, in the order the pairs first name
them. The query sets are its distinct query sets; a query set whose scans all lie in one database
(its own run, in the zone protocols) takes that database's place in the order, so that database i
and query set i are the same run there, as PointNetVLAD's evaluation assumes. Query set j's
entries name database i (with the query's true matches in it) exactly when (i, j) is a pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vinebench.eval.groundtruth import true_matches

if TYPE_CHECKING:
    import pandas as pd

    from vinebench.protocols.base import Split


@dataclass(frozen=True)
class EvaluationPair:
    label: str
    database: int   # index into EvaluationSets.databases
    queries: int    # index into EvaluationSets.query_sets


@dataclass(frozen=True, eq=False)
class EvaluationSets:
    databases: list[np.ndarray]    # table rows of each database
    query_sets: list[np.ndarray]   # table rows of each query set
    pairs: list[EvaluationPair]    # in the split's order
    matches: dict[tuple[int, int], list[np.ndarray]]  # (database, query set) -> per query, its
    #                                                    true matches as indices into the database

    @property
    def all_pairs(self) -> bool:
        """Whether the pairs are every (i, j) with i != j over as many databases as query sets:
        then PointNetVLAD's loop over all such (i, j) scores exactly this cell's pairs."""
        n = len(self.databases)
        every = {(i, j) for i in range(n) for j in range(n) if i != j}
        return len(self.query_sets) == n and {(p.database, p.queries) for p in self.pairs} == every


def evaluation_sets(table: pd.DataFrame, split: Split) -> EvaluationSets:
    databases = _distinct([p.database for p in split.pairs])
    query_sets = _distinct([p.queries for p in split.pairs])
    query_sets.sort(key=lambda q: _own_database(q, databases))
    db_index = {tuple(rows): i for i, rows in enumerate(databases)}
    q_index = {tuple(rows): j for j, rows in enumerate(query_sets)}
    xy = table[["easting", "northing"]].to_numpy(np.float64)
    pairs, matches = [], {}
    for p in split.pairs:
        i, j = db_index[tuple(p.database)], q_index[tuple(p.queries)]
        pairs.append(EvaluationPair(p.label, i, j))
        matches[i, j] = true_matches(xy[p.database], xy[p.queries], split.positive_radius)
    return EvaluationSets(databases, query_sets, pairs, matches)


def _distinct(row_sets: list[np.ndarray]) -> list[np.ndarray]:
    seen: dict[tuple, np.ndarray] = {}
    for rows in row_sets:
        seen.setdefault(tuple(rows), rows)
    return list(seen.values())


def _own_database(queries: np.ndarray, databases: list[np.ndarray]) -> float:
    """The index of the first database holding every scan of `queries` (after all when none)."""
    for i, rows in enumerate(databases):
        if np.isin(queries, rows).all():
            return i
    return float("inf")
