"""An open-addressing hash index of int64 keys in two tensors, for the kernel-map searches."""

from __future__ import annotations

import torch

# Fibonacci hashing multiplier (2^64 / golden ratio, as a signed int64).
_GOLDEN = -7046029254386353131
_EMPTY = -1


class KeyIndex:
    """Row numbers of unique non-negative int64 keys, looked up by open addressing in two tensors.

    Built and probed with vectorised gathers and scatters only, so it runs on CPU and CUDA alike.
    Which key claims a contested slot may vary between runs on CUDA; lookups do not.
    """

    def __init__(self, keys: torch.Tensor, load: int = 8):
        n = int(keys.numel())
        bits = max(6, (max(n, 1) * load - 1).bit_length())
        self._shift = 64 - bits
        self._mask = (1 << bits) - 1
        cap = 1 << bits
        self.table_keys = torch.full((cap,), _EMPTY, dtype=torch.int64, device=keys.device)
        self.table_rows = torch.full((cap,), _EMPTY, dtype=torch.int64, device=keys.device)
        slots = self._hash(keys)
        pending = torch.arange(n, device=keys.device)
        while pending.numel():
            free = self.table_keys.index_select(0, slots) == _EMPTY
            fi = free.nonzero().squeeze(1)
            cand, cs = pending.index_select(0, fi), slots.index_select(0, fi)
            self.table_rows.index_copy_(0, cs, cand)  # contested slots: one candidate wins
            won = self.table_rows.index_select(0, cs) == cand
            wi = won.nonzero().squeeze(1)
            self.table_keys.index_copy_(0, cs.index_select(0, wi),
                                        keys.index_select(0, cand.index_select(0, wi)))
            lost = free.logical_not_()
            lost.index_fill_(0, fi.index_select(0, won.logical_not_().nonzero().squeeze(1)), True)
            li = lost.nonzero().squeeze(1)
            pending = pending.index_select(0, li)
            slots = (slots.index_select(0, li) + 1) & self._mask

    def _hash(self, keys: torch.Tensor) -> torch.Tensor:
        # Fibonacci hashing: the top bits of key * golden (int64 products wrap, on CPU and CUDA).
        return ((keys * _GOLDEN) >> self._shift) & self._mask

    def find(self, queries: torch.Tensor) -> torch.Tensor:
        """Row of each query key, or -1 where the key is absent (same shape as `queries`)."""
        shape = queries.shape
        q = queries.reshape(-1)
        slots = self._hash(q)
        keys = self.table_keys.index_select(0, slots)
        match = keys == q
        result = torch.where(match, self.table_rows.index_select(0, slots), _EMPTY)
        todo = (keys != _EMPTY).logical_and_(match.logical_not_()).nonzero().squeeze(1)
        slots = slots.index_select(0, todo)
        while todo.numel():
            slots = (slots + 1) & self._mask
            keys = self.table_keys.index_select(0, slots)
            match = keys == q.index_select(0, todo)
            hit = match.nonzero().squeeze(1)
            if hit.numel():
                result.index_copy_(0, todo.index_select(0, hit),
                                   self.table_rows.index_select(0, slots.index_select(0, hit)))
            more = (keys != _EMPTY).logical_and_(match.logical_not_()).nonzero().squeeze(1)
            todo, slots = todo.index_select(0, more), slots.index_select(0, more)
        return result.reshape(shape)
