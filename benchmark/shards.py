"""Shards: the K-th of N deterministic slices of a suite's cells, for N machines or a job array.

A cell (method, protocol) writes one record; a learned method's cell also trains (or finds) one
model per distinct training set of the protocol's splits (vinebench.train.cells.group_splits).
Cells that would train the same model (the same method spec on protocols sharing a training set)
are kept in one slice, so no two shards train one model or write one record. The groups, in the
suite's cell order, go one by one to the slice holding the fewest cells so far (the lowest index on
a tie): every machine that reads the same suite and data computes the same slices, and the N
slices together hold every cell exactly once.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from vinebench.errors import VinebenchError

Cell = tuple[str, str]  # (method spec, protocol name)
MAX_SHARDS = 10_000


@dataclass(frozen=True)
class Shard:
    index: int  # K, from 1
    count: int  # N

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"


def parse_shard(text: str) -> Shard:
    """`K/N` as a Shard; anything else is a one-line error."""
    match = re.fullmatch(r"\s*(\d{1,12})\s*/\s*(\d{1,12})\s*", str(text))
    if match is not None and int(match[2]) > MAX_SHARDS:
        raise VinebenchError(f"--shard {text!r}: N is at most {MAX_SHARDS}, more slices than any "
                             f"suite has cells: give K/N with N <= {MAX_SHARDS}")
    if match is None or not 1 <= int(match[1]) <= int(match[2]):
        raise VinebenchError(f"--shard {text!r}: give K/N with 1 <= K <= N, for example 1/4 "
                             "(a SLURM array: --shard $((SLURM_ARRAY_TASK_ID + 1))/$SLURM_ARRAY_TASK_COUNT)")
    return Shard(int(match[1]), int(match[2]))


def cell_groups(cells: Sequence[Cell], trainings: Callable[[Cell], Sequence[str]]) -> list[list[Cell]]:
    """The cells in groups that share a model: `trainings(cell)` names the models the cell trains
    (empty for a method that trains nothing); groups in the order of their first cell."""
    parent = list(range(len(cells)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[str, int] = {}
    for i, cell in enumerate(cells):
        for model in trainings(cell):
            if model in owner:
                parent[root(i)] = root(owner[model])
            else:
                owner[model] = i
    groups: dict[int, list[Cell]] = {}
    for i, cell in enumerate(cells):
        groups.setdefault(root(i), []).append(cell)
    return sorted(groups.values(), key=lambda g: cells.index(g[0]))


def slices(groups: Sequence[Sequence[Cell]], count: int) -> list[list[Cell]]:
    """The groups dealt into `count` slices, each group whole, to the slice with the fewest cells."""
    out: list[list[Cell]] = [[] for _ in range(count)]
    for group in groups:
        smallest = min(range(count), key=lambda k: (len(out[k]), k))
        out[smallest].extend(group)
    return out


def shard_cells(cells: Sequence[Cell], shard: Shard,
                trainings: Callable[[Cell], Sequence[str]]) -> list[Cell]:
    """The cells of slice `shard`, in the suite's order."""
    mine = set(slices(cell_groups(cells, trainings), shard.count)[shard.index - 1])
    return [c for c in cells if c in mine]
