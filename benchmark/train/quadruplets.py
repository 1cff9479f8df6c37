"""PointNetVLAD's training tuples, seeded, with hard negatives mined from cached descriptors.

A tuple is laid out as the lazy quadruplet loss reads it (vinebench.methods.quadruplet): the query,
`positives` of its positives, `negatives` of its negatives, and one other negative. As in the
original code's get_query_tuple:

- each epoch visits the queries (training scans with at least `positives` positives) in a random
  order, `batch_size / tuple size` tuples a batch (the incomplete last batch is dropped);
- the positives are a random choice among the query's positives (closer than the positive radius);
- the negatives lie beyond the non-negative radius: until epoch `mine_from`, a random choice; from
  it on, the `hard` closest to the query in descriptor space among up to `sampled` random ones,
  then random others;
- the other negative is a random scan beyond the query's non-negative radius that is none of its
  negatives nor a positive of one (the original code's choice).

The descriptors for mining are computed once at the start of the epoch, with the network as it is
then, for the epoch's queries and a pool of `pool` random training scans (or all of them); the
original code refreshes its cache of every training scan's descriptor every 700 queries and embeds
the query at its step. An epoch's batches are a function of (seed, epoch, those descriptors), and
the descriptors of the network at an epoch's start, so a resumed run draws the batches an
uninterrupted one draws.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vinebench.errors import VinebenchError
from vinebench.train.recipes import QuadrupletSettings
from vinebench.train.sampler import EpochSampler

QUADRUPLET_STREAM = 3  # distinguishes this sampler's random stream from the others'

# (training scan indices) -> (len(indices), d) descriptors of the network as it is
Embed = Callable[[np.ndarray], np.ndarray]


class QuadrupletSampler(EpochSampler):
    def __init__(self, positives: Sequence[np.ndarray], non_negatives: Sequence[np.ndarray],
                 batch_size: int, seed: int, settings: QuadrupletSettings,
                 max_batches: int | None = None):
        self.settings = settings
        if batch_size % settings.size:
            raise VinebenchError(f"batch size {batch_size}: give a multiple of {settings.size}, "
                                 "the elements of one tuple")
        self.tuples_per_batch = batch_size // settings.size
        self.batch_size, self.seed, self.max_batches = int(batch_size), int(seed), max_batches
        self.positives = [np.asarray(p, dtype=np.int64) for p in positives]
        self.non_negatives = [np.asarray(p, dtype=np.int64) for p in non_negatives]
        self.n = self.elements = len(self.positives)
        self.queries = np.array([i for i, p in enumerate(self.positives)
                                 if len(p) >= settings.positives], dtype=np.int64)
        if len(self.queries) < self.tuples_per_batch:
            raise VinebenchError(
                f"only {len(self.queries)} training scans have {settings.positives} positives, "
                f"fewer than the {self.tuples_per_batch} tuples of a batch: use a smaller "
                "--batch-size or data with more revisited places")
        self.epoch = 0

    def epoch_queries(self, epoch: int) -> list[np.ndarray]:
        """The queries of each batch of `epoch`, in order."""
        rng = self._rng(epoch, 0)
        order = self.queries[rng.permutation(len(self.queries))]
        count = len(order) // self.tuples_per_batch
        if self.max_batches is not None:
            count = min(count, self.max_batches)
        return [order[b * self.tuples_per_batch:(b + 1) * self.tuples_per_batch]
                for b in range(count)]

    def mining_items(self, epoch: int, queries: list[np.ndarray]) -> np.ndarray:
        """The sorted training scans whose descriptors `epoch` mines with (empty before
        `mine_from`)."""
        if epoch + 1 < self.settings.mine_from:
            return np.zeros(0, dtype=np.int64)
        pool = self.settings.pool
        if pool is None or pool >= self.n:
            return np.arange(self.n, dtype=np.int64)
        chosen = self._rng(epoch, 1).choice(self.n, size=pool, replace=False)
        return np.union1d(chosen, np.concatenate(queries) if queries else chosen)

    def batches(self, epoch: int, embed: Embed | None = None) -> list[np.ndarray]:
        """The batches of `epoch`, each the concatenation of its tuples; from `mine_from` on,
        `embed` gives the descriptors to mine the hard negatives with."""
        queries = self.epoch_queries(epoch)
        items = self.mining_items(epoch, queries)
        cached = None
        if len(items):
            if embed is None:
                raise VinebenchError(f"epoch {epoch + 1} mines hard negatives: it needs descriptors")
            vectors = np.asarray(embed(items), dtype=np.float64)
            cached = (items, vectors)
        rng = self._rng(epoch, 2)
        return [np.concatenate([self._tuple(int(q), rng, cached) for q in batch])
                for batch in queries]

    def next_epoch(self, embed: Embed | None = None) -> list[np.ndarray]:
        batches = self.batches(self.epoch, embed)
        self.epoch += 1
        return batches

    def _tuple(self, query: int, rng: np.random.Generator,
               cached: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        s = self.settings
        positives = rng.choice(self.positives[query], size=s.positives, replace=False)
        negatives_of_query = np.setdiff1d(np.arange(self.n), self.non_negatives[query])
        if len(negatives_of_query) < s.negatives:
            raise VinebenchError(f"training scan {query} has {len(negatives_of_query)} scans "
                                 f"beyond the non-negative radius, fewer than the {s.negatives} "
                                 "negatives of a tuple: use more training data")
        hard = self._hard(query, negatives_of_query, rng, cached)
        rest = np.setdiff1d(negatives_of_query, hard)
        negatives = np.r_[hard, rng.choice(rest, size=s.negatives - len(hard), replace=False)]
        near = np.unique(np.concatenate([[query], self.positives[query], negatives,
                                         *(self.positives[n] for n in negatives)]))
        others = np.setdiff1d(negatives_of_query, near)
        if len(others) == 0:
            raise VinebenchError(f"training scan {query}: every scan beyond its non-negative "
                                 "radius is one of its negatives or their positives, so a tuple "
                                 "has no other negative: use more training data")
        other = others[int(rng.integers(len(others)))]
        return np.r_[query, positives, negatives, other].astype(np.int64)

    def _hard(self, query: int, negatives: np.ndarray, rng: np.random.Generator,
              cached: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        s = self.settings
        if cached is None or s.hard == 0:
            return np.zeros(0, dtype=np.int64)
        items, vectors = cached
        known = negatives[np.isin(negatives, items)]
        if len(known) > s.sampled:
            known = rng.choice(known, size=s.sampled, replace=False)
        if len(known) == 0:
            return np.zeros(0, dtype=np.int64)
        at = np.searchsorted(items, known)
        q = vectors[np.searchsorted(items, query)]
        distance = ((vectors[at] - q) ** 2).sum(axis=1)
        order = np.argsort(distance, kind="stable")[:s.hard]
        return known[order]

    def _rng(self, epoch: int, purpose: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, QUADRUPLET_STREAM, epoch, purpose])
