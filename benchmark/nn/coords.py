"""Coordinate sets and kernel maps of the sparse engine.

A coordinate set holds the integer voxel coordinates (batch, x, y, z) of one tensor stride, sorted by
a packed int64 key (batch, then x, y, z, so each batch item's rows are contiguous). A kernel map lists,
for every kernel offset, the (input row, output row) pairs that the offset connects. Maps are built
once per (input stride, output stride, kernel size) and cached in the coordinate manager that all
tensors of one batch share:
- a query for offset d is the packed key of the output voxel plus a constant (packing is linear),
  looked up among the input set's keys with an open-addressing hash index (`SEARCH = "hash"`, the
  default) or by `torch.searchsorted` on the sorted keys (`SEARCH = "sorted"`); both give the same
  pairs;
- odd kernels on one set search half the offsets and mirror the other half (d and -d swap roles);
- a broad phase skips voxels that a cell count at a coarser stride shows to have no neighbours (most
  of them in sparse clouds);
- an even kernel as large as its stride (the 2x2x2 stride-2 convolutions) needs no search: each
  input voxel has exactly one pair, with its parent in the coarser set.

Conventions follow MinkowskiEngine, so that its checkpoints load and give the same numbers:
- kernel offsets are enumerated with x fastest, then y, then z;
- an odd kernel spans [-(k // 2), k // 2] around the output voxel, an even one [0, k - 1];
- offsets are multiplied by the tensor stride of the input (the finer) coordinate set;
- a strided coordinate is floor(c / s) * s, so negative coordinates round down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from vinebench.nn.kernelmap import KernelMap
from vinebench.nn.keyindex import KeyIndex

# Room left around the input's bounding box, in voxels at stride 1: strided coordinates and kernel
# offsets stay inside the packed box, so adding an offset to a packed key never wraps onto another
# voxel.
MARGIN = 1 << 12
# Number of (offset, voxel) queries searched at once when a kernel map is built; bounds memory.
QUERY_CHUNK = 1 << 22
# How kernel maps look keys up: "hash" (open addressing) or "sorted" (torch.searchsorted).
SEARCH = "hash"
# Skip the search for voxels that a cheap cell count shows to have no neighbours.
BROAD_PHASE = True


def kernel_offsets(kernel_size: int, dimension: int = 3) -> list[tuple[int, ...]]:
    """Offsets of a hyper-cubic kernel in MinkowskiEngine's order (x fastest), in units of stride."""
    if kernel_size < 1:
        raise ValueError(f"kernel size must be positive, not {kernel_size}")
    if kernel_size % 2:
        axis = list(range(-(kernel_size // 2), kernel_size // 2 + 1))
    else:
        axis = list(range(kernel_size))
    offsets: list[tuple[int, ...]] = [()]
    for _ in range(dimension):  # each new axis varies slower than the ones before it
        offsets = [o + (a,) for a in axis for o in offsets]
    return offsets


@dataclass(eq=False)
class CoordinateSet:
    """The voxels of one tensor stride: coordinates (N, 1 + D) int64 and their sorted packed keys."""

    stride: int
    coordinates: torch.Tensor
    keys: torch.Tensor
    _index: KeyIndex | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return int(self.keys.numel())

    @property
    def index(self) -> KeyIndex:
        """A hash index of the keys (built on first use)."""
        if self._index is None:
            self._index = KeyIndex(self.keys)
        return self._index

    def find(self, queries: torch.Tensor) -> torch.Tensor:
        """Row of each query key in this set, or -1."""
        if SEARCH == "sorted":
            n = len(self)
            if n == 0:
                return torch.full_like(queries, -1)
            pos = torch.searchsorted(self.keys, queries).clamp_(max=n - 1)
            found = self.keys.index_select(0, pos.reshape(-1)).reshape(pos.shape)
            return torch.where(found == queries, pos, -1)
        return self.index.find(queries)

    @property
    def batch_index(self) -> torch.Tensor:
        return self.coordinates[:, 0]


class CoordinateManager:
    """The coordinate sets and kernel maps of one batch of sparse tensors.

    Built from the stride-1 coordinates of the input; strided sets are derived from it on demand and
    every kernel map is built once and reused by all layers that need it.
    """

    def __init__(self, coordinates: torch.Tensor, batch_size: int | None = None, stride: int = 1):
        if coordinates.dim() != 2 or coordinates.shape[1] < 2:
            raise ValueError("coordinates must be an (N, 1 + D) integer tensor (batch, x, y, z)")
        if coordinates.dtype.is_floating_point or coordinates.dtype == torch.bool:
            raise TypeError(f"coordinates must be integers, not {coordinates.dtype}")
        coordinates = coordinates.to(torch.int64)
        self.device = coordinates.device
        self.dimension = coordinates.shape[1] - 1
        n = coordinates.shape[0]
        if n:
            lo = coordinates[:, 1:].amin(0) - MARGIN
            hi = coordinates[:, 1:].amax(0) + MARGIN
            nb = int(coordinates[:, 0].max()) + 1
            if int(coordinates[:, 0].min()) < 0:
                raise ValueError("batch indices must be non-negative")
        else:
            lo = torch.full((self.dimension,), -MARGIN, dtype=torch.int64, device=self.device)
            hi = -lo
            nb = 0
        self.batch_size = max(nb, int(batch_size or 0))
        self._lo = lo
        sizes = [int(v) for v in (hi - lo + 1).tolist()]
        # key = ((b * S0 + x0) * S1 + x1) * S2 + x2 with x_i measured from the box's lower corner
        weights = [1] * self.dimension
        for i in range(self.dimension - 2, -1, -1):
            weights[i] = weights[i + 1] * sizes[i + 1]
        self._batch_weight = weights[0] * sizes[0]
        if self._batch_weight * max(self.batch_size, 1) >= (1 << 62):
            raise ValueError("coordinates span too large a box to pack into 64-bit keys")
        self._weights = torch.tensor(weights, dtype=torch.int64, device=self.device)
        self._axis_weights = weights
        self._sets: dict[int, CoordinateSet] = {}
        self._maps: dict[tuple, KernelMap] = {}
        self._parents: dict[tuple[int, int], torch.Tensor] = {}
        self._derived_from: dict[int, int] = {}
        self.input_order: torch.Tensor | None = None
        keys = self.pack(coordinates)
        sorted_keys, order = torch.sort(keys)
        if n > 1 and bool((sorted_keys[1:] == sorted_keys[:-1]).any()):
            raise ValueError("coordinates must be unique: quantise the points first")
        self.input_order = order
        self._sets[stride] = CoordinateSet(stride, coordinates[order], sorted_keys)
        self.input_stride = stride

    # ---- keys --------------------------------------------------------------------------------
    def pack(self, coordinates: torch.Tensor) -> torch.Tensor:
        rel = coordinates[:, 1:] - self._lo
        return coordinates[:, 0] * self._batch_weight + (rel * self._weights).sum(1)

    def unpack(self, keys: torch.Tensor) -> torch.Tensor:
        out = torch.empty((keys.numel(), 1 + self.dimension), dtype=torch.int64, device=keys.device)
        rest = keys
        out[:, 0] = torch.div(rest, self._batch_weight, rounding_mode="floor")
        rest = rest - out[:, 0] * self._batch_weight
        for i, w in enumerate(self._axis_weights):
            q = torch.div(rest, w, rounding_mode="floor")
            out[:, 1 + i] = q + self._lo[i]
            rest = rest - q * w
        return out

    def offset_delta(self, offset: tuple[int, ...], scale: int) -> int:
        return sum(int(o) * scale * w for o, w in zip(offset, self._axis_weights))

    # ---- coordinate sets ---------------------------------------------------------------------
    def coordinate_set(self, stride: int) -> CoordinateSet:
        """The set at `stride`, derived by striding the nearest finer set if it does not exist yet."""
        if stride in self._sets:
            return self._sets[stride]
        finer = [s for s in self._sets if s < stride and stride % s == 0]
        if not finer:
            raise ValueError(f"no coordinate set at a tensor stride dividing {stride} "
                             f"(have {sorted(self._sets)})")
        if stride > MARGIN // 4:
            raise ValueError(f"tensor stride {stride} is too large for this engine")
        base = max(finer)
        src = self._sets[base].coordinates
        strided = src.clone()
        strided[:, 1:] = torch.div(src[:, 1:], stride, rounding_mode="floor") * stride
        keys, inverse = torch.unique(self.pack(strided), sorted=True, return_inverse=True)
        cset = CoordinateSet(stride, self.unpack(keys), keys)
        self._sets[stride] = cset
        self._parents[(base, stride)] = inverse  # row in `cset` of each row of the finer set
        self._derived_from[stride] = base
        return cset

    def has_stride(self, stride: int) -> bool:
        return stride in self._sets

    # ---- kernel maps -------------------------------------------------------------------------
    def kernel_map(self, in_stride: int, out_stride: int, kernel_size: int) -> KernelMap:
        """Pairs of the convolution from the set at `in_stride` to the set at `out_stride`.

        Offsets are in units of `in_stride`; each output voxel o reads the input voxels
        o + offset * in_stride that exist.
        """
        key = (in_stride, out_stride, kernel_size)
        if key not in self._maps:
            self._maps[key] = self._build_map(in_stride, out_stride, kernel_size)
        return self._maps[key]

    def transposed_map(self, in_stride: int, out_stride: int, kernel_size: int) -> KernelMap:
        """Pairs of the transposed convolution from `in_stride` back onto the set at `out_stride`."""
        if out_stride not in self._sets:
            raise ValueError(f"a transposed convolution writes onto an existing coordinate set; "
                             f"there is none at tensor stride {out_stride}")
        return self.kernel_map(out_stride, in_stride, kernel_size).transposed()

    def _build_map(self, in_stride: int, out_stride: int, kernel_size: int) -> KernelMap:
        src = self.coordinate_set(in_stride)
        dst = self.coordinate_set(out_stride)
        offsets = kernel_offsets(kernel_size, self.dimension)
        volume = len(offsets)
        if (kernel_size - 1) * in_stride >= MARGIN // 2:
            raise ValueError(f"kernel size {kernel_size} at tensor stride {in_stride} is too large")
        if kernel_size % 2 == 0 and out_stride == in_stride * kernel_size and src is not dst:
            return self._tiling_map(src, dst, kernel_size)
        same = src is dst
        identity = None
        todo = list(range(volume))
        mirror = False
        if same:
            # The zero offset connects every voxel to itself.
            identity = offsets.index((0,) * self.dimension)
            todo.remove(identity)
            if kernel_size % 2 == 1:
                # Offsets j and volume - 1 - j are opposite: search one half, mirror the other.
                todo = list(range(volume // 2))
                mirror = True
        rows = None  # output rows that can have neighbours at all (None: all of them)
        radius = kernel_size // 2
        cell = 2 * radius * in_stride
        if (BROAD_PHASE and mirror and todo and len(dst) and cell <= MARGIN // 4
                and (len(todo) > 16 or self.has_stride(cell))):
            rows = self._rows_with_neighbours(dst, radius)
        deltas = [self.offset_delta(o, in_stride) for o in offsets]
        found = self._search(src, dst, deltas, todo, rows)
        if mirror:
            for k in list(found):
                i, o = found[k]
                found[volume - 1 - k] = (o, i)
        return self._assemble(volume, len(src), len(dst), found, identity)

    def _search(self, src: CoordinateSet, dst: CoordinateSet, deltas: list[int], todo: list[int],
                rows: torch.Tensor | None) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        """For each offset k in `todo`: (input rows, output rows) with key(in) = key(out) + delta."""
        found: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        n_in = len(src)
        out_keys = dst.keys if rows is None else dst.keys[rows]
        n_q = int(out_keys.numel())
        if not (n_in and n_q and todo):
            return found
        delta_t = torch.tensor(deltas, dtype=torch.int64, device=self.device)
        per_chunk = max(1, QUERY_CHUNK // n_q)
        for c0 in range(0, len(todo), per_chunk):
            ks = todo[c0:c0 + per_chunk]
            idx_k = torch.tensor(ks, dtype=torch.int64, device=self.device)
            queries = out_keys.unsqueeze(0) + delta_t[idx_k].unsqueeze(1)  # (k, n_q)
            pos = src.find(queries)
            hit = pos >= 0
            flat = hit.reshape(-1).nonzero().squeeze(1)  # row-major: grouped by offset
            in_rows = pos.reshape(-1).index_select(0, flat)
            col = flat % n_q
            out_rows = col if rows is None else rows.index_select(0, col)
            counts = hit.sum(1).tolist()
            start = 0
            for j, k in enumerate(ks):
                cnt = counts[j]
                if cnt:
                    found[k] = (in_rows[start:start + cnt], out_rows[start:start + cnt])
                start += cnt
        return found

    def _rows_with_neighbours(self, cset: CoordinateSet, radius: int) -> torch.Tensor | None:
        """Rows of `cset` with another voxel within `radius` (in units of its stride) on every axis.

        A broad phase for sparse sets. The coordinate set at stride 2 * radius * stride groups the
        voxels into cells that hold each voxel's neighbourhood in its own cell plus one neighbouring
        cell per axis (on the side of the cell the voxel sits in): a voxel alone in those 2^D cells
        has no neighbours and needs no search. Returns None (search every row) when most voxels
        share their cell anyway.
        """
        stride = cset.stride
        cell = 2 * radius * stride
        cells = self.coordinate_set(cell)
        inverse = self.parent_index(stride, cell)
        counts = torch.bincount(inverse, minlength=len(cells))
        total = counts.index_select(0, inverse)
        if float((total > 1).float().mean()) > 0.2:
            return None  # dense: most voxels have neighbours, search them all
        pos = cset.coordinates[:, 1:] - cells.coordinates.index_select(0, inverse)[:, 1:]
        steps = torch.where(pos < radius * stride, -cell, cell) * self._weights  # (N, D)
        base = cells.keys.index_select(0, inverse)
        shifts = []
        for mask in range(1, 1 << self.dimension):
            shift = torch.zeros_like(base)
            for axis in range(self.dimension):
                if mask >> axis & 1:
                    shift = shift + steps[:, axis]
            shifts.append(shift)
        hit = cells.find(base.unsqueeze(0) + torch.stack(shifts))  # (2^D - 1, N)
        near = counts.index_select(0, hit.clamp(min=0).reshape(-1)).reshape(hit.shape)
        total = total + torch.where(hit >= 0, near, 0).sum(0)
        return (total > 1).nonzero().squeeze(1)

    def parent_index(self, fine: int, coarse: int) -> torch.Tensor:
        """Row in the set at stride `coarse` of each voxel of the set at stride `fine`."""
        key = (fine, coarse)
        if key in self._parents:
            return self._parents[key]
        dst = self.coordinate_set(coarse)
        base = self._derived_from.get(coarse)
        if base is not None and base > fine and base % fine == 0:
            parent = self._parents[(base, coarse)].index_select(0, self.parent_index(fine, base))
        else:
            src = self.coordinate_set(fine)
            strided = src.coordinates.clone()
            strided[:, 1:] = torch.div(strided[:, 1:], coarse, rounding_mode="floor") * coarse
            parent = dst.find(self.pack(strided))
            if len(src) and bool((parent < 0).any()):
                raise ValueError("the coarser coordinate set does not cover the finer one")
        self._parents[key] = parent
        return parent

    def _tiling_map(self, src: CoordinateSet, dst: CoordinateSet, kernel_size: int) -> KernelMap:
        """An even kernel whose size equals the stride factor tiles each output cell: every input
        voxel has exactly one (output voxel, offset) pair, found from its strided coordinate."""
        c = src.coordinates
        parent = self.parent_index(src.stride, dst.stride)
        parent_coords = dst.coordinates.index_select(0, parent)
        rel = torch.div(c[:, 1:] - parent_coords[:, 1:], src.stride, rounding_mode="floor")
        offset = torch.zeros_like(parent)
        for axis in range(self.dimension - 1, -1, -1):  # x fastest
            offset = offset * kernel_size + rel[:, axis]
        volume = kernel_size ** self.dimension
        order = torch.argsort(offset, stable=True)
        counts = torch.bincount(offset, minlength=volume).tolist()
        segments, start = [], 0
        for k, cnt in enumerate(counts):
            if cnt:
                segments.append((k, start, start + cnt))
            start += cnt
        return KernelMap(volume, len(src), len(dst), order, parent.index_select(0, order), segments,
                         None, tiling=True)

    def _assemble(self, volume: int, n_in: int, n_out: int,
                  found: dict[int, tuple[torch.Tensor, torch.Tensor]],
                  identity: int | None) -> KernelMap:
        in_parts, out_parts, segments = [], [], []
        start = 0
        for k in range(volume):
            if k in found:
                i, o = found[k]
                in_parts.append(i)
                out_parts.append(o)
                segments.append((k, start, start + i.numel()))
                start += i.numel()
        empty = torch.empty(0, dtype=torch.int64, device=self.device)
        in_index = torch.cat(in_parts) if in_parts else empty
        out_index = torch.cat(out_parts) if out_parts else empty
        return KernelMap(volume, n_in, n_out, in_index, out_index, segments, identity)

    def clear_maps(self) -> None:
        self._maps.clear()
