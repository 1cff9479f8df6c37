"""Kernel maps of the sparse engine, and how a convolution adds its products onto output rows.

A kernel map lists, for every kernel offset, the (input row, output row) pairs that the offset
connects (vinebench.nn.coords builds them); its RowSums plan adds one product per pair onto the
output rows in pair order without a scatter-add.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch


@dataclass(eq=False)
class KernelMap:
    """Pairs (in_index[i], out_index[i]) of a convolution, grouped by kernel offset.

    `segments` lists (offset index, start, end) of the non-empty groups in `in_index`/`out_index`.
    When the input and output sets are the same, the centre offset of an odd kernel connects every
    voxel to itself; it is kept out of the pair lists and named by `identity` instead, so that the
    convolution can apply it as one dense matrix product.
    """

    kernel_volume: int
    n_in: int
    n_out: int
    in_index: torch.Tensor
    out_index: torch.Tensor
    segments: list[tuple[int, int, int]]
    identity: int | None = None
    # Every input row appears in exactly one pair (an even kernel as large as its stride); after
    # transposing, every output row does.
    tiling: bool = False
    transposed_: bool = False
    _transposed: KernelMap | None = field(default=None, repr=False)
    _row_sums: RowSums | None = field(default=None, repr=False)

    @property
    def pairs(self) -> int:
        return int(self.in_index.numel()) + (self.n_in if self.identity is not None else 0)

    def row_sums(self) -> RowSums:
        """How the pairs' products add onto the output rows (built on first use)."""
        if self._row_sums is None:
            self._row_sums = RowSums.of(self.out_index, self.n_out)
        return self._row_sums

    def transposed(self) -> KernelMap:
        """The same pairs with inputs and outputs swapped (the map of the transposed convolution)."""
        if self._transposed is None:
            t = KernelMap(self.kernel_volume, self.n_out, self.n_in, self.out_index, self.in_index,
                          self.segments, self.identity, self.tiling, not self.transposed_)
            t._transposed = self
            self._transposed = t
        return self._transposed


@dataclass(eq=False)
class RowSums:
    """A plan to add products, one per pair, onto their output rows in pair order without a
    scatter-add: the output rows sorted by their number of pairs, most first (`order`: the row
    at each sorted position; `position`: the sorted position of each row), and the pairs sorted
    by their rank among their row's pairs, then by their row's position (`pairs`). The pairs of
    rank j then belong to the first `sizes[j]` sorted rows, one each and in order, so adding them
    is one contiguous addition: each row receives its products in pair order (for a kernel map,
    offset order), the same sums as adding one offset after the other.
    """

    order: torch.Tensor
    position: torch.Tensor
    pairs: torch.Tensor
    sizes: list[int]

    @classmethod
    def of(cls, rows: torch.Tensor, n_rows: int) -> RowSums:
        """The plan for pairs whose products go to `rows` (values in [0, n_rows))."""
        n_pairs = rows.numel()
        counts = torch.bincount(rows, minlength=n_rows)
        order = torch.argsort(counts, descending=True, stable=True)
        position = torch.empty_like(order)
        position[order] = torch.arange(n_rows, device=rows.device)
        by_row = torch.argsort(rows, stable=True)
        first = torch.cumsum(counts, 0) - counts  # index in by_row of each row's first pair
        rank = torch.empty_like(rows)
        rank[by_row] = torch.arange(n_pairs, device=rows.device) - first.index_select(
            0, rows.index_select(0, by_row))
        pairs = torch.argsort(rank * n_rows + position.index_select(0, rows))
        sizes = torch.bincount(rank).tolist() if n_pairs else []
        return cls(order, position, pairs, sizes)

    def add(self, out: torch.Tensor, products: torch.Tensor) -> torch.Tensor:
        """`out` (n_rows, C) with each pair's row of `products` (n_pairs, C) added onto its
        output row in pair order; a new tensor."""
        acc = out.index_select(0, self.order)
        start = 0
        for size in self.sizes:
            acc[:size] += products.index_select(0, self.pairs[start:start + size])
            start += size
        return acc.index_select(0, self.position)
