"""Whole networks on the sparse engine against the same layers written with dense torch ops.

On a small grid the sparse network must equal a dense reference that applies conv3d,
conv_transpose3d, layer/batch norm and GeM to the voxel grids of each tensor stride, masked to the
occupied voxels. This checks the composition: strided coordinate sets, transposed convolutions back
onto the encoder's voxels, concatenation order, residuals, LayerNorm over channels, ECA, GeM.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from vinebench.methods.minkowski_nets import MinkLoc3Dv2, MinkUNeXtVINE
from vinebench.nn import BatchNorm, Convolution, ConvolutionTranspose, SparseTensor

LO, SIZE = -16, 32  # grid [-16, 16): LO is a multiple of the deepest stride (16)


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def voxels(batch: int, density: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    axis = torch.arange(LO, LO + SIZE)
    grid = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    parts = []
    for b in range(batch):
        pts = grid[torch.rand(len(grid), generator=g) < density]
        parts.append(torch.cat([torch.full((len(pts), 1), b), pts], 1))
    return torch.cat(parts)


class Dense:
    """Dense grids (B, C, n, n, n) per tensor stride, masked to the sparse tensor's voxels."""

    def __init__(self, x: SparseTensor):
        self.manager = x.manager
        self.batch = x.batch_size
        self.masks: dict[int, torch.Tensor] = {}

    def index(self, coords: torch.Tensor, stride: int):
        idx = torch.div(coords[:, 1:] - LO, stride, rounding_mode="floor")
        return coords[:, 0], idx[:, 0], idx[:, 1], idx[:, 2]

    def mask(self, stride: int) -> torch.Tensor:
        if stride not in self.masks:
            n = SIZE // stride
            m = torch.zeros(self.batch, 1, n, n, n, dtype=torch.float64)
            b, i, j, k = self.index(self.manager.coordinate_set(stride).coordinates, stride)
            m[b, 0, i, j, k] = 1.0
            self.masks[stride] = m
        return self.masks[stride]

    def grid(self, x: SparseTensor) -> torch.Tensor:
        n = SIZE // x.stride
        d = torch.zeros(self.batch, x.features.shape[1], n, n, n, dtype=torch.float64)
        b, i, j, k = self.index(x.coordinates, x.stride)
        d[b, :, i, j, k] = x.features
        return d

    @staticmethod
    def weight(conv, transposed: bool) -> torch.Tensor:
        kern = conv.kernel if conv.kernel.dim() == 3 else conv.kernel.unsqueeze(0)
        k = conv.kernel_size
        w = kern.detach().reshape(k, k, k, kern.shape[1], kern.shape[2])  # [z, y, x, in, out]
        return w.permute(3, 4, 2, 1, 0) if transposed else w.permute(4, 3, 2, 1, 0)

    def conv(self, conv: Convolution, d: torch.Tensor, stride: int) -> tuple[torch.Tensor, int]:
        k = conv.kernel_size
        lo = k // 2 if k % 2 else 0
        out = F.conv3d(F.pad(d, (lo, k - 1 - lo) * 3), self.weight(conv, False), stride=conv.stride)
        if conv.bias is not None:
            out = out + conv.bias.detach().reshape(1, -1, 1, 1, 1)
        s = stride * conv.stride
        return out * self.mask(s), s

    def tconv(self, conv: ConvolutionTranspose, d: torch.Tensor, stride: int):
        out = F.conv_transpose3d(d, self.weight(conv, True), stride=conv.stride)
        s = stride // conv.stride
        return out * self.mask(s), s

    def bn(self, bn: BatchNorm, d, stride):
        m = bn.bn
        out = F.batch_norm(d, m.running_mean, m.running_var, m.weight, m.bias, False, 0.0, m.eps)
        return out * self.mask(stride)

    def ln(self, ln, d, stride):
        out = F.layer_norm(d.movedim(1, -1), ln.normalized_shape, ln.weight, ln.bias, ln.eps)
        return out.movedim(-1, 1) * self.mask(stride)

    def mean(self, d, stride):
        m = self.mask(stride)
        return (d * m).sum((2, 3, 4)) / m.sum((2, 3, 4)).clamp(min=1)

    def gem(self, gem, d, stride):
        p = float(gem.p)
        pooled = self.mean(d.clamp(min=gem.eps).pow(p) * self.mask(stride), stride)
        return pooled.pow(1.0 / p)


def next_block(D: Dense, blk, d, s):
    out = F.gelu(D.ln(blk.norm, D.conv(blk.conv, d, s)[0], s))
    out = F.gelu(D.ln(blk.norm1, D.conv(blk.pwconv1, out, s)[0], s))
    out = D.ln(blk.norm2, D.conv(blk.pwconv2, out, s)[0], s)
    res = d if blk.downsample is None else D.bn(blk.downsample[1], D.conv(blk.downsample[0], d, s)[0], s)
    return F.gelu(out + res) * D.mask(s)


def dense_vine(net: MinkUNeXtVINE, D: Dense, d: torch.Tensor) -> torch.Tensor:
    def stage(conv, bn, d, s):
        d, s = D.conv(conv, d, s)
        return F.relu(D.bn(bn, d, s)), s

    d, s = stage(net.conv0p1s1, net.bn0, d, 1)
    d, s = stage(net.conv1p1s2, net.bn1, d, s)
    d = next_block(D, net.block1[0], d, s)
    d, s = stage(net.conv2p2s2, net.bn2, d, s)
    d = next_block(D, net.block2[0], d, s)
    d, s = stage(net.conv3p4s2, net.bn3, d, s)
    b3p8 = d = next_block(D, net.block3[0], d, s)
    d, s = stage(net.conv4p8s2, net.bn4, d, s)
    d = next_block(D, net.block4[0], d, s)
    d, s = D.tconv(net.convtr4p16s2, d, s)
    d = F.relu(D.bn(net.bntr4, d, s))
    d = next_block(D, net.block5[0], torch.cat([d, b3p8], 1), s)
    d, s = D.tconv(net.convtr5p8s2, d, s)
    assert s == 4
    return D.gem(net.GeM_pool, d, s)


def eca_block(D: Dense, blk, d, s):
    out = F.relu(D.bn(blk.norm1, D.conv(blk.conv1, d, s)[0], s))
    out = D.bn(blk.norm2, D.conv(blk.conv2, out, s)[0], s)
    y = torch.sigmoid(blk.eca.conv(D.mean(out, s).unsqueeze(1)).squeeze(1))
    out = out * y[:, :, None, None, None]
    res = d if blk.downsample is None else D.bn(blk.downsample[1], D.conv(blk.downsample[0], d, s)[0], s)
    return F.relu(out + res) * D.mask(s)


def dense_minkloc(net: MinkLoc3Dv2, D: Dense, d: torch.Tensor) -> torch.Tensor:
    fpn = net.backbone
    d, s = D.conv(fpn.conv0, d, 1)
    d = F.relu(D.bn(fpn.bn0, d, s))
    maps = []
    for i, (conv, bn, block) in enumerate(zip(fpn.convs, fpn.bn, fpn.blocks)):
        d, s = D.conv(conv, d, s)
        d = eca_block(D, block[0], F.relu(D.bn(bn, d, s)), s)
        if i in (1, 2):
            maps.append((d, s))
    d, s = D.conv(fpn.conv1x1[0], d, s)
    for i, tconv in enumerate(fpn.tconvs):
        d, s = D.tconv(tconv, d, s)
        lateral, ls = maps[-i - 1]
        assert ls == s
        d = d + D.conv(fpn.conv1x1[i + 1], lateral, s)[0]
    assert s == 4
    return D.gem(net.pooling.pooling, d, s)


def randomise(net: torch.nn.Module, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in net.state_dict().items():
            if name.endswith("running_var"):
                t.copy_(0.5 + torch.rand(t.shape, generator=g, dtype=t.dtype))
            elif name.endswith("running_mean") or name.endswith(".bias"):
                t.copy_(0.1 * torch.randn(t.shape, generator=g, dtype=t.dtype))
            elif name.endswith("norm.weight") or name.endswith("norm1.weight") \
                    or name.endswith("norm2.weight") or name.endswith("bn.weight"):
                t.copy_(1.0 + 0.2 * torch.randn(t.shape, generator=g, dtype=t.dtype))


@pytest.mark.parametrize("arch", ["minkunext_vine", "minkloc3dv2"])
def test_network_equals_its_dense_reference(arch):
    torch.manual_seed(0)
    net = (MinkUNeXtVINE() if arch == "minkunext_vine" else MinkLoc3Dv2()).double().eval()
    randomise(net, 1)
    coords = voxels(2, 0.06, seed=4)
    x = SparseTensor.from_coordinates(coords, torch.ones(len(coords), 1, dtype=torch.float64))
    with torch.no_grad():
        got = net(x)
        D = Dense(x)
        ref = (dense_vine if arch == "minkunext_vine" else dense_minkloc)(net, D, D.grid(x))
    assert got.shape == ref.shape == (2, 192 if arch == "minkunext_vine" else 256)
    torch.testing.assert_close(got, ref, rtol=1e-9, atol=1e-9)
