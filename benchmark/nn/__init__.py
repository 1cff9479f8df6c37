"""A small sparse-convolution engine in plain PyTorch.

Integer voxel coordinates with a tensor stride (`SparseTensor`, `CoordinateManager`), kernel maps by
sorted-key search, convolution as gather -> matmul -> scatter per kernel offset, strided and
transposed convolutions, BatchNorm / per-voxel LayerNorm, ReLU / GELU, and GeM / average / max
pooling per batch item. Weights keep MinkowskiEngine's layout (kernel volume, C_in, C_out) and its
offset order, so checkpoints of MinkowskiEngine networks load. Runs wherever PyTorch runs.
"""

from vinebench.nn.coords import CoordinateManager, CoordinateSet, kernel_offsets
from vinebench.nn.kernelmap import KernelMap
from vinebench.nn.modules import (BatchNorm, Convolution, ConvolutionTranspose, GeM, GELU,
                                  GlobalAvgPool, GlobalMaxPool, LayerNorm, ReLU, add,
                                  kaiming_normal_)
from vinebench.nn.tensor import SparseTensor, cat

__all__ = [
    "BatchNorm", "Convolution", "ConvolutionTranspose", "CoordinateManager", "CoordinateSet", "GELU",
    "GeM", "GlobalAvgPool", "GlobalMaxPool", "KernelMap", "LayerNorm", "ReLU", "SparseTensor", "add",
    "cat", "kaiming_normal_", "kernel_offsets",
]
