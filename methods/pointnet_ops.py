"""The per-point operations of the PointNet family at inference and in training: 1x1
convolutions as matrix products on a (B, N, C) layout, BatchNorms folded into them at inference,
and LPD-Net's neighbour search and edge convolutions (vinebench.methods.pointnet_nets uses them)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def pointwise(conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """A 1 x 1 convolution (C_in -> C_out), or a (1, C_in) one on a single channel, applied to
    channels-last features (..., C_in) -> (..., C_out). It is the convolution over (B, C, N, ...)
    computed as one matrix product, several times faster on CPU."""
    return F.linear(x, conv.weight.flatten(1), conv.bias)


def channel_norm(norm: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """BatchNorm `norm` (2-D or 1-D, with its running statistics and training mode) over every
    position of channels-last features (..., C), as it normalises (B, C, ...) features."""
    c = x.shape[-1]
    flat = x.reshape(-1, c, 1, 1) if isinstance(norm, nn.BatchNorm2d) else x.reshape(-1, c)
    return norm(flat).view(x.shape)


# Inference folds each BatchNorm (then a per-channel affine map of its running statistics) into
# the matrix product before it, and takes ReLU after a max pool (both are monotone), so a layer
# costs one product and no passes over its output for the norm: the same values to float
# rounding. Training, and evaluation with gradients, take the plain layers.


def folding(norm: nn.Module | None) -> bool:
    return norm is not None and not norm.training and not torch.is_grad_enabled()


def folded(weight: torch.Tensor, bias: torch.Tensor | None,
           norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """(C_out, C_in) weight and bias of an eval-mode BatchNorm applied after x W^T + bias."""
    alpha = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    beta = norm.bias - norm.running_mean * alpha
    return weight * alpha[:, None], beta if bias is None else bias * alpha + beta


def conv_norm(conv: nn.Conv2d, norm: nn.Module | None, x: torch.Tensor,
              relu: bool = False) -> torch.Tensor:
    """norm(pointwise(conv, x)), then ReLU when `relu`; without a norm, the product alone."""
    if folding(norm):
        y = F.linear(x, *folded(conv.weight.flatten(1), conv.bias, norm))
    elif not torch.is_grad_enabled() and norm is None:
        y = pointwise(conv, x)
    else:
        y = pointwise(conv, x)
        if norm is not None:
            y = channel_norm(norm, y)
        return F.relu(y) if relu else y
    return y.relu_() if relu else y


def max_over_points(conv: nn.Conv2d, norm: nn.Module | None, x: torch.Tensor,
                    dim: int = 1) -> torch.Tensor:
    """relu(norm(pointwise(conv, x))) of channels-last features, max-pooled over axis `dim` (the
    N points of (B, N, C_in), or the k neighbours of (B, N, k, C_in) with dim=2).

    At inference the bias is added after the pool: rounding x + b is monotone in x, so the
    maximum of the sums is the sum at the maximum, bit for bit, and the products' output is
    written once, without the bias broadcast into it first.
    """
    if torch.is_grad_enabled() or (norm is not None and norm.training):
        return conv_norm(conv, norm, x, relu=True).amax(dim=dim)
    weight, bias = conv.weight.flatten(1), conv.bias
    if norm is not None:
        weight, bias = folded(weight, bias, norm)
    pooled = F.linear(x, weight).amax(dim=dim)
    if bias is not None:
        pooled += bias
    return pooled.relu_()


def normalised_(x: torch.Tensor, dim: int) -> torch.Tensor:
    """F.normalize(x, dim=dim) written into x, the same values: at inference it spares a new
    tensor of x's size (on the CPU, most of the normalisation's time is its output's first use)."""
    return x.div_(torch.linalg.vector_norm(x, 2, dim, keepdim=True).clamp_min_(1e-12))


def knn(points: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, k) indices of each point's k nearest points in (B, N, C), itself included.

    Points in 3-D on the CPU go to a KD-tree (scipy), which ranks exact float64 distances and is
    several times faster there than ranking N^2 scores. Otherwise each row is ranked by
    |b|^2 - 2 a.b, the squared distance less the row's constant |a|^2, KNN_ROWS rows of one cloud
    at a time (each row's scores and ranking are its own: a block of rows stays in cache and bounds
    memory). Which of several equidistant points is taken can differ between the two.
    """
    if searches_kd_tree(points):
        return kd_tree_knn(points, k)
    out = []
    for p in points:
        squares = (p * p).sum(dim=1)[None, :]
        out.append(torch.cat([torch.addmm(squares, p[s:s + KNN_ROWS], p.T, alpha=-2).topk(
            k, dim=1, largest=False).indices for s in range(0, len(p), KNN_ROWS)]))
    return torch.stack(out)


KNN_ROWS = 512  # rows of a cloud ranked at once by `knn`


def searches_kd_tree(points: torch.Tensor) -> bool:
    """Whether `knn` searches the (B, N, C) points with a KD-tree (3-D points on the CPU)."""
    return points.device.type == "cpu" and points.shape[2] <= 3


def kd_tree_knn(points: torch.Tensor, k: int) -> torch.Tensor:
    """`knn` of 3-D points on the CPU: each cloud's exact float64 KD-tree query (scipy)."""
    import numpy as np
    from scipy.spatial import cKDTree

    clouds = points.detach().to(torch.float64).numpy()
    workers = torch.get_num_threads()
    index = [cKDTree(c).query(c, k=k, workers=workers)[1].reshape(len(c), k) for c in clouds]
    return torch.from_numpy(np.stack(index).astype(np.int64))


def gather_neighbours(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(B, N, C) features at (B, N, k) neighbour indices -> (B, N, k, C), whole rows at a time."""
    b, n, c = x.shape
    rows = flat_rows(index).reshape(-1)
    return x.reshape(b * n, c).index_select(0, rows).view(b, n, index.shape[2], c)


def flat_rows(index: torch.Tensor) -> torch.Tensor:
    """(B, N, k) neighbour indices within each cloud -> (B * N, k) rows of the clouds' points
    laid end to end."""
    b, n, k = index.shape
    return (index + torch.arange(0, b * n, n, device=index.device).view(b, 1, 1)).view(b * n, k)


def edge_terms(x: torch.Tensor, conv: nn.Conv2d,
               norm: nn.Module | None) -> tuple[torch.Tensor, torch.Tensor, bool]:
    """The two per-point terms of an edge convolution (see edge_conv) and whether `norm` is
    folded into them."""
    c = x.shape[2]
    w, bias = conv.weight.flatten(1), conv.bias
    fold = folding(norm)
    if fold:
        w, bias = folded(w, bias, norm)
    return F.linear(x, w[:, :c] - w[:, c:], bias), F.linear(x, w[:, c:]), fold


def edge_conv(x: torch.Tensor, near: torch.Tensor, conv: nn.Conv2d,
              norm: nn.Module | None = None) -> torch.Tensor:
    """A 1x1 convolution (2C -> C') of the edge features [f_i, f_j - f_i] of (B, N, C) features
    at (B, N, k) neighbour indices -> (B, N, k, C'); given `norm`, then the norm and ReLU.

    With W = [W_c, W_d], an edge gives (W_c - W_d) f_i + W_d f_j + b: both terms are computed per
    point and the second gathered, which spares the convolution over N x k edges.
    """
    own, other, fold = edge_terms(x, conv, norm)
    y = gather_neighbours(other, near).add_(own.unsqueeze(2))
    if fold:
        return y.relu_()
    return y if norm is None else F.relu(channel_norm(norm, y))


NEIGHBOUR_CHUNK = 4096  # points whose edges are made and pooled at once at inference (one cloud)


def pooled_edges(edges, near: torch.Tensor, conv: nn.Conv2d, norm: nn.Module) -> torch.Tensor:
    """max_over_points(conv, norm, e, dim=2) of the (B, N, k, C) edge features e, at inference,
    made and pooled NEIGHBOUR_CHUNK points at a time, never all at once: (B, N, C').

    `edges(points, rows)` gives the (r, k, C) edges of the points `points` (a slice of the B * N
    points laid end to end) from their (r, k) neighbours' rows there (`flat_rows`). The same
    values as the whole tensor gives: each edge's product and each maximum are computed alike.
    """
    b, n, _ = near.shape
    rows = flat_rows(near)
    weight, bias = folded(conv.weight.flatten(1), conv.bias, norm)
    out = torch.empty((b * n, weight.shape[0]), dtype=weight.dtype, device=weight.device)
    for start in range(0, b * n, NEIGHBOUR_CHUNK):
        part = slice(start, start + NEIGHBOUR_CHUNK)
        torch.amax(F.linear(edges(part, rows[part]), weight), dim=1, out=out[part])
    return out.add_(bias).relu_().view(b, n, -1)


def pooled_neighbours(values: torch.Tensor, near: torch.Tensor) -> torch.Tensor:
    """Each point's maximum of the (B * N, C) per-point `values` over its (B, N, k) neighbours,
    NEIGHBOUR_CHUNK points at a time: (B * N, C). A pooled edge convolution whose edges are the
    neighbours' features alone is this of their products: the product of each neighbour once per
    point instead of once per edge, the same values."""
    b, n, k = near.shape
    rows = flat_rows(near)
    out = torch.empty((b * n, values.shape[1]), dtype=values.dtype, device=values.device)
    for start in range(0, b * n, NEIGHBOUR_CHUNK):
        part = rows[start:start + NEIGHBOUR_CHUNK]
        torch.amax(values.index_select(0, part.reshape(-1)).view(len(part), k, -1), dim=1,
                   out=out[start:start + NEIGHBOUR_CHUNK])
    return out
