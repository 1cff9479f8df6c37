"""Sparse convolution and pooling as plain PyTorch operations (CPU and CUDA alike).

A convolution is a sum over kernel offsets of gather -> matrix product -> scatter-add along the pairs
of its kernel map. The centre offset of a convolution that keeps its coordinates connects each voxel
to itself and is applied as one dense product without gather or scatter. A 2x2x2 stride-2 (tiling)
map gathers its inputs once, computes one product per offset into one buffer and scatters once; its
transpose writes each output row exactly once (index_copy_, no accumulation).

Sums over offsets are accumulated in a fixed order, so results are deterministic on CPU; on CUDA,
index_add_ accumulates with atomics and the last bits may differ between runs.

On CPU a scatter-add of one offset's products (distinct rows: an offset links an output voxel to
at most one input) is `index_put_(accumulate=True)`, which gives the values index_add_ gives
without dispatching one addition per row; with repeated rows its threads would add in any order.
"""

from __future__ import annotations

import torch

from vinebench.nn.coords import KernelMap


def _add_distinct(out: torch.Tensor, index: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """out[index[i]] += rows[i] in place for distinct `index` values; returns `out`."""
    if out.device.type == "cpu":
        return out.index_put_((index,), rows, accumulate=True)
    return out.index_add_(0, index, rows)


def _segment_products(x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """x[in_index] @ W[k] for every pair, in pair order: one gather, one product per offset."""
    xg = x.index_select(0, kmap.in_index)
    y = x.new_empty((xg.shape[0], weight.shape[2]))
    for k, s, e in kmap.segments:
        torch.mm(xg[s:e], weight[k], out=y[s:e])
    return y


def _forward(x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    if kmap.tiling:
        y = _segment_products(x, weight, kmap)
        if kmap.transposed_:  # every output row receives exactly one product
            return y.new_empty((kmap.n_out, y.shape[1])).index_copy_(0, kmap.out_index, y)
        out = y.new_zeros((kmap.n_out, y.shape[1]))
        for _, s, e in kmap.segments:
            _add_distinct(out, kmap.out_index[s:e], y[s:e])
        return out
    return _gather_mm_scatter(x, weight, kmap, kmap.in_index, kmap.out_index, kmap.n_out)


def _gather_mm_scatter(x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap,
                       gather: torch.Tensor, scatter: torch.Tensor, rows: int) -> torch.Tensor:
    """Sum over the map's offsets k of x[gather] @ W[k] added onto rows scatter, in offset order;
    the identity offset is one dense product."""
    if kmap.identity is not None:
        out = x.mm(weight[kmap.identity])
    else:
        out = x.new_zeros((rows, weight.shape[2]))
    for k, s, e in kmap.segments:
        _add_distinct(out, scatter[s:e], x.index_select(0, gather[s:e]).mm(weight[k]))
    return out


def _backward_input(grad: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    return _gather_mm_scatter(grad, weight.transpose(1, 2), kmap, kmap.out_index, kmap.in_index,
                              kmap.n_in)


def _backward_weight(x: torch.Tensor, grad: torch.Tensor, weight: torch.Tensor,
                     kmap: KernelMap) -> torch.Tensor:
    gw = torch.zeros_like(weight)
    if kmap.identity is not None:
        gw[kmap.identity] = x.t().mm(grad)
    in_index, out_index = kmap.in_index, kmap.out_index
    for k, s, e in kmap.segments:
        gw[k] = x.index_select(0, in_index[s:e]).t().mm(grad.index_select(0, out_index[s:e]))
    return gw


class SparseConvolutionFunction(torch.autograd.Function):
    """y[o] = sum over pairs (i, o, k) of x[i] @ W[k]; W is (kernel volume, C_in, C_out)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
        x = x.contiguous()
        ctx.kmap = kmap
        ctx.save_for_backward(x, weight)
        return _forward(x, weight, kmap)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, weight = ctx.saved_tensors
        grad = grad.contiguous()
        gx = _backward_input(grad, weight, ctx.kmap) if ctx.needs_input_grad[0] else None
        gw = _backward_weight(x, grad, weight, ctx.kmap) if ctx.needs_input_grad[1] else None
        return gx, gw, None


def sparse_conv(x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """Features on the output set of `kmap` from features `x` on its input set."""
    if weight.dim() == 2:
        weight = weight.unsqueeze(0)
    if weight.shape[0] != kmap.kernel_volume:
        raise ValueError(f"weight has {weight.shape[0]} kernel offsets, the map {kmap.kernel_volume}")
    if x.shape[0] != kmap.n_in:
        raise ValueError(f"input has {x.shape[0]} rows, the kernel map expects {kmap.n_in}")
    if torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad):
        return SparseConvolutionFunction.apply(x, weight, kmap)
    return _forward(x.contiguous(), weight, kmap)


# ---- global pooling per batch item ---------------------------------------------------------------
def _counts(batch_index: torch.Tensor, batch_size: int, dtype: torch.dtype) -> torch.Tensor:
    ones = torch.ones_like(batch_index, dtype=dtype)
    return torch.zeros(batch_size, dtype=dtype, device=batch_index.device).index_add_(
        0, batch_index, ones)


def global_sum(x: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
    out = x.new_zeros((batch_size, x.shape[1]))
    return out.index_add(0, batch_index, x)


def global_avg(x: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
    """Mean of the voxels' features per batch item; an item without voxels gets zeros."""
    counts = _counts(batch_index, batch_size, x.dtype).clamp_(min=1)
    return global_sum(x, batch_index, batch_size) / counts.unsqueeze(1)


def global_max(x: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
    """Maximum of the voxels' features per batch item; an item without voxels gets zeros."""
    idx = batch_index.unsqueeze(1).expand(-1, x.shape[1])
    out = x.new_full((batch_size, x.shape[1]), float("-inf"))
    out = out.scatter_reduce(0, idx, x, reduce="amax", include_self=True)
    empty = _counts(batch_index, batch_size, x.dtype) == 0
    return torch.where(empty.unsqueeze(1), torch.zeros_like(out), out)


def gem(x: torch.Tensor, batch_index: torch.Tensor, batch_size: int, p: torch.Tensor,
        eps: float = 1e-6) -> torch.Tensor:
    """Generalised mean per batch item: (mean of clamp(x, eps) ** p) ** (1 / p)."""
    if torch.is_grad_enabled() and (p.requires_grad or x.requires_grad):
        return global_avg(x.clamp(min=eps).pow(p), batch_index, batch_size).pow(1.0 / p)
    e = float(p)  # a scalar exponent takes torch's fast paths (p = 3: x * x * x)
    return global_avg(x.clamp(min=eps).pow_(e), batch_index, batch_size).pow_(1.0 / e)
