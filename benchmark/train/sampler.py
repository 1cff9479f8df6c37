"""MinkLoc3Dv2's batch sampler, seeded, and the split of a batch into chunks and across ranks.

An epoch's batches are built as MinkLoc3Dv2's BatchSampler builds them: repeatedly take a random
unused element as anchor and one of its positives (a random unused one if any is left, else any),
append the pair to the batch, and flush the batch once it holds `batch_size` elements (the last,
smaller one too when it has at least two pairs). Anchors without positives are skipped. Each epoch's
batches are a function of (seed, epoch) alone, so the sampler's state is the number of the next
epoch, and a resumed run draws exactly the batches an uninterrupted one would.

A batch is embedded in chunks of `chunk` elements (multistage backprop); under
DistributedDataParallel chunk j goes to rank j % world, so every chunk, and with it every BatchNorm
statistic, is the same as in a single-process run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vinebench.errors import VinebenchError

PAIR = 2
SAMPLER_STREAM = 1  # distinguishes the sampler's random stream from the augmentation's


class EpochSampler:
    """What the samplers share: seeded epochs and the state a checkpoint keeps (the next epoch)."""

    seed: int
    batch_size: int
    max_batches: int | None
    epoch: int
    elements: int

    def state_dict(self) -> dict:
        return {"seed": self.seed, "batch_size": self.batch_size, "max_batches": self.max_batches,
                "elements": self.elements, "epoch": self.epoch}

    def load_state_dict(self, state: dict) -> None:
        mine = self.state_dict()
        for key in ("seed", "batch_size", "max_batches", "elements"):
            if state.get(key) != mine[key]:
                raise VinebenchError(f"sampler state has {key}={state.get(key)!r}, this run "
                                     f"{mine[key]!r}")
        self.epoch = int(state["epoch"])


class PairBatchSampler(EpochSampler):
    def __init__(self, positives: Sequence[np.ndarray], batch_size: int, seed: int,
                 max_batches: int | None = None):
        if batch_size < 2 * PAIR or batch_size % PAIR:
            raise VinebenchError(f"batch size {batch_size}: the pair sampler needs an even batch "
                                 f"size of at least {2 * PAIR}")
        if max_batches is not None and max_batches < 1:
            raise VinebenchError(f"max_batches must be positive or None, not {max_batches}")
        self.positives = [np.asarray(p, dtype=np.int64) for p in positives]
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.max_batches = max_batches
        self.elements = len(self.positives)
        self.epoch = 0

    def batches(self, epoch: int) -> list[np.ndarray]:
        """The batches of `epoch` (element indices; an element may repeat as a fallback positive)."""
        rng = np.random.default_rng([self.seed, SAMPLER_STREAM, epoch])
        n = len(self.positives)
        items = list(range(n))            # unused elements; removal swaps in the last one
        where = list(range(n))            # where[e]: position of e in items, -1 once used
        out: list[np.ndarray] = []
        current: list[int] = []

        def take(e: int) -> None:
            at, last = where[e], items.pop()
            if last != e:
                items[at] = last
                where[last] = at
            where[e] = -1

        while True:
            if len(current) >= self.batch_size or not items:
                if len(current) >= 2 * PAIR:
                    out.append(np.array(current, dtype=np.int64))
                    current = []
                    if self.max_batches is not None and len(out) >= self.max_batches:
                        break
                if not items:
                    break
            anchor = items[int(rng.integers(len(items)))]
            take(anchor)
            positives = self.positives[anchor]
            if len(positives) == 0:
                continue
            unused = [int(p) for p in positives if where[p] >= 0]
            if unused:
                second = unused[int(rng.integers(len(unused)))]
                take(second)
            else:
                second = int(positives[int(rng.integers(len(positives)))])
            current += [anchor, second]
        return out

    def next_epoch(self, embed=None) -> list[np.ndarray]:
        """The next epoch's batches (`embed` is for samplers that mine; pairs need none)."""
        batches = self.batches(self.epoch)
        self.epoch += 1
        return batches

def chunk_slices(batch_size: int, chunk: int) -> list[slice]:
    """The chunks of a batch of `batch_size` elements: consecutive slices of `chunk` elements."""
    return [slice(s, min(s + chunk, batch_size)) for s in range(0, batch_size, chunk)]


def shard(n_chunks: int, rank: int, world: int) -> list[int]:
    """The chunk numbers rank `rank` of `world` embeds: j with j % world == rank."""
    return list(range(rank, n_chunks, world))
