"""Layers on sparse tensors, with MinkowskiEngine's parameter names and shapes.

- Convolution / ConvolutionTranspose: parameter `kernel` of shape (kernel volume, C_in, C_out), or
  (C_in, C_out) for a 1x1x1 kernel at stride 1 (MinkowskiEngine stores those as a plain matrix);
  optional `bias` of shape (1, C_out).
- BatchNorm wraps torch.nn.BatchNorm1d as `.bn` (names `bn.weight`, `bn.running_mean`, ...).
- LayerNorm normalises each voxel over its channels (`weight`, `bias`), like the seed's LayerNorm.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vinebench.nn import batchstats, functional as SF
from vinebench.nn.coords import kernel_offsets
from vinebench.nn.tensor import SparseTensor


def kaiming_normal_(kernel: torch.Tensor, mode: str = "fan_out") -> None:
    """Kaiming-normal init with the ReLU gain, as MinkowskiEngine's `utils.kaiming_normal_`.

    MinkowskiEngine computes the fans of a (K, C_in, C_out) kernel as (C_in * K, C_out * K), and
    those of a 2-D kernel (the (C_in, C_out) matrix of a 1x1x1 convolution) as torch does for a
    Linear weight (C_out, C_in): fan_in = size(1) = C_out and fan_out = size(0) = C_in. So a 1x1x1
    kernel initialised with mode 'fan_out' gets std sqrt(2 / C_in), not sqrt(2 / C_out).
    """
    if kernel.dim() == 2:
        fan_in, fan_out = kernel.shape[1], kernel.shape[0]
    elif kernel.dim() == 3:
        fan_in, fan_out = kernel.shape[1] * kernel.shape[0], kernel.shape[2] * kernel.shape[0]
    else:
        raise ValueError(f"a kernel is (K, C_in, C_out) or (C_in, C_out), not {tuple(kernel.shape)}")
    if mode not in ("fan_in", "fan_out"):
        raise ValueError(f"mode must be 'fan_in' or 'fan_out', not {mode!r}")
    fan = fan_in if mode == "fan_in" else fan_out
    with torch.no_grad():
        kernel.normal_(0.0, math.sqrt(2.0) / math.sqrt(fan))


class _ConvolutionBase(nn.Module):
    transposed = False

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1,
                 bias: bool = False, dimension: int = 3):
        super().__init__()
        if stride < 1:
            raise ValueError(f"stride must be a positive integer, not {stride}")
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.kernel_size = kernel_size
        self.stride = stride
        self.dimension = dimension
        self.kernel_volume = len(kernel_offsets(kernel_size, dimension))
        self.use_mm = self.kernel_volume == 1 and stride == 1
        shape = (in_channels, out_channels) if self.use_mm else (
            self.kernel_volume, in_channels, out_channels)
        self.kernel = nn.Parameter(torch.empty(shape))
        self.bias = nn.Parameter(torch.empty(1, out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        fan = (self.out_channels if self.transposed else self.in_channels) * self.kernel_volume
        bound = 1.0 / math.sqrt(fan)
        with torch.no_grad():
            self.kernel.uniform_(-bound, bound)
            if self.bias is not None:
                self.bias.uniform_(-bound, bound)

    def _kernel_map(self, x: SparseTensor):
        raise NotImplementedError

    def forward(self, x: SparseTensor) -> SparseTensor:
        if x.features.shape[1] != self.in_channels:
            raise ValueError(f"{type(self).__name__} expects {self.in_channels} channels, "
                             f"got {x.features.shape[1]}")
        if self.use_mm:
            out = x.features.mm(self.kernel)
            cset = x.cset
        else:
            kmap, cset = self._kernel_map(x)
            out = SF.sparse_conv(x.features, self.kernel, kmap)
        if self.bias is not None:
            out = out + self.bias
        return SparseTensor(out, x.manager, cset)

    def extra_repr(self) -> str:
        return (f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, "
                f"stride={self.stride}, bias={self.bias is not None}")


class Convolution(_ConvolutionBase):
    """Sparse convolution; at stride 2 the output lives on the strided coordinates of the input."""

    def _kernel_map(self, x: SparseTensor):
        out_stride = x.stride * self.stride
        kmap = x.manager.kernel_map(x.stride, out_stride, self.kernel_size)
        return kmap, x.manager.coordinate_set(out_stride)


class ConvolutionTranspose(_ConvolutionBase):
    """Transposed sparse convolution back onto the existing finer coordinate set (not generative)."""

    transposed = True

    def _kernel_map(self, x: SparseTensor):
        if x.stride % self.stride:
            raise ValueError(f"cannot upsample tensor stride {x.stride} by {self.stride}")
        out_stride = x.stride // self.stride
        kmap = x.manager.transposed_map(x.stride, out_stride, self.kernel_size)
        return kmap, x.manager.coordinate_set(out_stride)


class BatchNorm(nn.Module):
    """BatchNorm over the voxels' features; in training mode under `batchstats.recording()` it
    logs its batch statistics instead of updating its running ones (see vinebench.nn.batchstats)."""

    def __init__(self, num_features: int, eps: float = 1e-5, momentum: float = 0.1):
        super().__init__()
        self.bn = nn.BatchNorm1d(num_features, eps=eps, momentum=momentum)

    def forward(self, x: SparseTensor) -> SparseTensor:
        log = batchstats.active_log()
        if log is None or not self.training:
            return x.replace(self.bn(x.features))
        f = x.features
        with torch.no_grad():
            var, mean = torch.var_mean(f.detach(), dim=0, correction=1)
        log.append((self, mean, var))
        return x.replace(F.batch_norm(f, None, None, self.bn.weight, self.bn.bias, True, 0.0,
                                      self.bn.eps))


class LayerNorm(nn.Module):
    """Per-voxel layer norm over channels."""

    def __init__(self, num_features: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_features))
        self.bias = nn.Parameter(torch.zeros(num_features))
        self.eps = eps
        self.normalized_shape = (num_features,)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.replace(F.layer_norm(x.features, self.normalized_shape, self.weight, self.bias,
                                      self.eps))


def no_grad_needed(t: torch.Tensor) -> bool:
    """True when nothing will differentiate through `t`, so it may be overwritten in place."""
    return not (torch.is_grad_enabled() and t.requires_grad)


class ReLU(nn.Module):
    """ReLU; with inplace=True it overwrites its input when no gradient flows through it."""

    def __init__(self, inplace: bool = False):
        super().__init__()
        self.inplace = inplace

    def forward(self, x: SparseTensor) -> SparseTensor:
        if self.inplace and no_grad_needed(x.features):
            return x.replace(F.relu_(x.features))
        return x.replace(F.relu(x.features))


class GELU(nn.Module):
    """GELU (exact, erf); with inplace=True it overwrites its input when no gradient flows."""

    def __init__(self, inplace: bool = False):
        super().__init__()
        self.inplace = inplace

    def forward(self, x: SparseTensor) -> SparseTensor:
        if self.inplace and no_grad_needed(x.features):
            return x.replace(torch.ops.aten.gelu_(x.features))
        return x.replace(F.gelu(x.features))


def add(a: SparseTensor, b: SparseTensor, inplace: bool = False) -> SparseTensor:
    """a + b on the same voxels; with inplace=True a's features are reused when no gradient flows."""
    a._check_same(b, "adding")
    if inplace and no_grad_needed(a.features) and no_grad_needed(b.features):
        return a.replace(a.features.add_(b.features))
    return a.replace(a.features + b.features)


class GlobalAvgPool(nn.Module):
    """(batch size, C) means of the features of each batch item."""

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return SF.global_avg(x.features, x.batch_index, x.batch_size)


class GlobalMaxPool(nn.Module):
    """(batch size, C) maxima of the features of each batch item."""

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return SF.global_max(x.features, x.batch_index, x.batch_size)


class GeM(nn.Module):
    """Generalised-mean pooling with a learnable exponent `p` (initialised to 3)."""

    def __init__(self, input_dim: int | None = None, p: float = 3.0, eps: float = 1e-6):
        super().__init__()
        self.input_dim = input_dim
        self.output_dim = input_dim
        self.p = nn.Parameter(torch.ones(1) * p)
        self.eps = eps

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return SF.gem(x.features, x.batch_index, x.batch_size, self.p, self.eps)
