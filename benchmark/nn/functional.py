"""Sparse convolution and pooling as plain PyTorch operations (CPU and CUDA alike).

A convolution is a sum over kernel offsets of gather -> matrix product -> add onto the output rows,
along the pairs of its kernel map. The products of all offsets go into one buffer, one product per
offset, and are added onto their rows by the map's RowSums plan (vinebench.nn.kernelmap): one
contiguous addition per rank of a pair among its row's pairs, no scatter-add. The centre offset of
a convolution that keeps its coordinates connects each voxel to itself and is one dense product
without gather, the first term of every row's sum. The transpose of a 2x2x2 stride-2 (tiling) map
writes each output row exactly once (index_copy_, no addition).

Every row's sum is accumulated in offset order, the order of adding one offset's products after the
other, so results are deterministic, on CUDA as on CPU, and the same bits as that order gives.
"""

from __future__ import annotations

import torch

from vinebench.nn.kernelmap import KernelMap


def _products(x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """x[in_index] @ W[k] for every pair, in pair order: one product per offset."""
    y = x.new_empty((kmap.in_index.numel(), weight.shape[2]))
    for k, s, e in kmap.segments:
        torch.mm(x.index_select(0, kmap.in_index[s:e]), weight[k], out=y[s:e])
    return y


def _forward(x: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    y = _products(x, weight, kmap)
    if kmap.tiling and kmap.transposed_:  # every output row receives exactly one product
        return y.new_empty((kmap.n_out, y.shape[1])).index_copy_(0, kmap.out_index, y)
    if kmap.identity is not None:
        out = x.mm(weight[kmap.identity])
    else:
        out = y.new_zeros((kmap.n_out, y.shape[1]))
    return kmap.row_sums().add(out, y)


def _backward_input(grad: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    return _forward(grad, weight.transpose(1, 2), kmap.transposed())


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
