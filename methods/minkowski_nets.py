"""MinkUNeXt, MinkUNeXt-VINE and MinkLoc3Dv2 on vinebench's sparse engine, layer for layer.

Module and parameter names follow the seed repositories (MinkUNeXt / MinkUNeXt-VINE: `conv0p1s1`,
`bn0`, `conv1p1s2`, `block1.0.pwconv1.kernel`, ..., `GeM_pool.p`; MinkLoc3Dv2: `backbone.conv0`,
`backbone.convs.0`, `backbone.blocks.0.0.eca.conv.weight`, ..., `pooling.pooling.p`), and every weight
keeps MinkowskiEngine's shape, so the seed's state dicts load unchanged. This module imports torch;
the method entries (vinebench.methods.minkowski) import it only when a network is built.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from vinebench.nn import (BatchNorm, Convolution, ConvolutionTranspose, GeM, GELU, LayerNorm, ReLU,
                          SparseTensor, add, cat, kaiming_normal_)
from vinebench.nn.functional import global_avg


def init_weights(model: nn.Module) -> None:
    """The seed's initialisation: Kaiming-normal (fan_out, ReLU) convolutions, BatchNorm 1 / 0.

    The fans are MinkowskiEngine's (see vinebench.nn.kaiming_normal_: a 1x1x1 kernel counts as a
    Linear weight). Transposed convolutions keep their default uniform init, as in MinkowskiEngine,
    where they are not MinkowskiConvolution instances.
    """
    for m in model.modules():
        if isinstance(m, Convolution):
            kaiming_normal_(m.kernel, mode="fan_out")
        if isinstance(m, BatchNorm):
            nn.init.constant_(m.bn.weight, 1.0)
            nn.init.constant_(m.bn.bias, 0.0)


# ---- MinkUNeXt family ----------------------------------------------------------------------------
class MinkNeXtBlock(nn.Module):
    """1x1x1 conv, LN, GELU; 3x3x3 conv to 4p, LN, GELU; 3x3x3 conv to p, LN; + residual; GELU."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, downsample: nn.Module | None = None):
        super().__init__()
        self.conv = Convolution(inplanes, planes, kernel_size=1)
        self.norm = LayerNorm(planes, eps=1e-6)
        self.pwconv1 = Convolution(planes, 4 * planes, kernel_size=3)
        self.norm1 = LayerNorm(4 * planes, eps=1e-6)
        self.pwconv2 = Convolution(4 * planes, planes, kernel_size=3)
        self.norm2 = LayerNorm(planes, eps=1e-6)
        self.gelu = GELU(inplace=True)  # only ever applied to fresh intermediates
        self.downsample = downsample

    def forward(self, x: SparseTensor) -> SparseTensor:
        out = self.gelu(self.norm(self.conv(x)))
        out = self.gelu(self.norm1(self.pwconv1(out)))
        out = self.norm2(self.pwconv2(out))
        residual = x if self.downsample is None else self.downsample(x)
        return self.gelu(add(out, residual, inplace=True))


def make_layer(inplanes: int, planes: int, block=MinkNeXtBlock, blocks: int = 1) -> nn.Sequential:
    """The seed's `_make_layer` at stride 1: a 1x1x1 conv + BatchNorm shortcut when widths differ."""
    downsample = None
    if inplanes != planes * block.expansion:
        downsample = nn.Sequential(Convolution(inplanes, planes * block.expansion, kernel_size=1),
                                   BatchNorm(planes * block.expansion))
    layers = [block(inplanes, planes, downsample=downsample)]
    for _ in range(1, blocks):
        layers.append(block(planes * block.expansion, planes))
    return nn.Sequential(*layers)


class _MinkUNeXtEncoder(nn.Module):
    PLANES = (32, 64, 128, 256, 192, 192, 128, 128)
    INIT_DIM = 32

    def _build_encoder(self, in_channels: int) -> None:
        p, init = self.PLANES, self.INIT_DIM
        self.conv0p1s1 = Convolution(in_channels, init, kernel_size=5)
        self.bn0 = BatchNorm(init)
        self.conv1p1s2 = Convolution(init, init, kernel_size=2, stride=2)
        self.bn1 = BatchNorm(init)
        self.block1 = make_layer(init, p[0])
        self.conv2p2s2 = Convolution(p[0], p[0], kernel_size=2, stride=2)
        self.bn2 = BatchNorm(p[0])
        self.block2 = make_layer(p[0], p[1])
        self.conv3p4s2 = Convolution(p[1], p[1], kernel_size=2, stride=2)
        self.bn3 = BatchNorm(p[1])
        self.block3 = make_layer(p[1], p[2])
        self.conv4p8s2 = Convolution(p[2], p[2], kernel_size=2, stride=2)
        self.bn4 = BatchNorm(p[2])
        self.block4 = make_layer(p[2], p[3])
        self.convtr4p16s2 = ConvolutionTranspose(p[3], p[4], kernel_size=2, stride=2)
        self.bntr4 = BatchNorm(p[4])
        self.block5 = make_layer(p[4] + p[2], p[4])
        self.relu = ReLU(inplace=True)

    def _encode(self, x: SparseTensor) -> tuple[SparseTensor, SparseTensor, SparseTensor]:
        """Runs up to block5 (tensor stride 8); returns it with the skips b1p2 and b2p4."""
        out = self.relu(self.bn0(self.conv0p1s1(x)))
        out = self.relu(self.bn1(self.conv1p1s2(out)))
        out_b1p2 = self.block1(out)
        out = self.relu(self.bn2(self.conv2p2s2(out_b1p2)))
        out_b2p4 = self.block2(out)
        out = self.relu(self.bn3(self.conv3p4s2(out_b2p4)))
        out_b3p8 = self.block3(out)
        out = self.relu(self.bn4(self.conv4p8s2(out_b3p8)))
        out = self.block4(out)
        out = self.relu(self.bntr4(self.convtr4p16s2(out)))
        out = self.block5(cat(out, out_b3p8))
        return out, out_b1p2, out_b2p4


class MinkUNeXt(_MinkUNeXtEncoder):
    """MinkUNeXt as the seed instantiates it: GeM descriptor ("global", 512-D by default) from the
    final 1x1x1 convolution at tensor stride 2.

    Like the seed, it also builds convtr7p2s2, bntr7 and block8, which forward() never uses; they
    count in the parameters (43,477,473) and are part of its checkpoints. With
    `intermediate_head=True` it also pools the output of convtr5p8s2 (tensor stride 4, 192
    channels: MinkUNeXt-VINE's descriptor) with a GeM of its own, `GeM_pool_intermediate`, as the
    "intermediate" descriptor of the design-choice variants.
    """

    DESCRIPTOR = "global"

    def __init__(self, in_channels: int = 1, out_channels: int = 512, intermediate_head: bool = False):
        super().__init__()
        p, init = self.PLANES, self.INIT_DIM
        self._build_encoder(in_channels)
        self.convtr5p8s2 = ConvolutionTranspose(p[4], p[5], kernel_size=2, stride=2)
        self.bntr5 = BatchNorm(p[5])
        self.block6 = make_layer(p[5] + p[1], p[5])
        self.convtr6p4s2 = ConvolutionTranspose(p[5], p[6], kernel_size=2, stride=2)
        self.bntr6 = BatchNorm(p[6])
        self.block7 = make_layer(p[6] + p[0], p[6])
        self.convtr7p2s2 = ConvolutionTranspose(p[6], p[7], kernel_size=2, stride=2)  # unused
        self.bntr7 = BatchNorm(p[7])  # unused
        self.block8 = make_layer(p[7] + init, p[7])  # unused
        self.final = Convolution(p[7], out_channels, kernel_size=1, bias=True)
        self.GeM_pool = GeM(input_dim=out_channels)
        if intermediate_head:
            self.GeM_pool_intermediate = GeM(input_dim=p[5])
        init_weights(self)

    def descriptors(self, x: SparseTensor) -> dict[str, torch.Tensor]:
        out, out_b1p2, out_b2p4 = self._encode(x)
        out = self.convtr5p8s2(out)
        found = {}
        if hasattr(self, "GeM_pool_intermediate"):
            found["intermediate"] = self.GeM_pool_intermediate(out)
        out = self.relu(self.bntr5(out))
        out = self.block6(cat(out, out_b2p4))
        out = self.relu(self.bntr6(self.convtr6p4s2(out)))
        out = self.block7(cat(out, out_b1p2))
        found["global"] = self.GeM_pool(self.final(out))
        return found

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return self.descriptors(x)["global"]


class MinkUNeXtVINE(_MinkUNeXtEncoder):
    """MinkUNeXt-VINE: the encoder and first decoder block, one transposed conv, GeM at stride 4
    (the "intermediate" descriptor)."""

    DESCRIPTOR = "intermediate"

    def __init__(self, in_channels: int = 1, out_channels: int = 192):
        super().__init__()
        p = self.PLANES
        self._build_encoder(in_channels)
        self.convtr5p8s2 = ConvolutionTranspose(p[4], p[5], kernel_size=2, stride=2)
        self.GeM_pool = GeM(input_dim=out_channels)
        init_weights(self)

    def descriptors(self, x: SparseTensor) -> dict[str, torch.Tensor]:
        out, _, _ = self._encode(x)
        return {"intermediate": self.GeM_pool(self.convtr5p8s2(out))}

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return self.descriptors(x)["intermediate"]


# ---- MinkLoc3Dv2 ---------------------------------------------------------------------------------
class ECALayer(nn.Module):
    """Efficient channel attention: per-item channel means -> Conv1d -> sigmoid -> scale."""

    def __init__(self, channels: int, gamma: int = 2, b: int = 1):
        super().__init__()
        t = int(abs((math.log2(channels) + b) / gamma))
        k = t if t % 2 else t + 1
        self.conv = nn.Conv1d(1, 1, kernel_size=k, padding=(k - 1) // 2, bias=False)
        self.sigmoid = nn.Sigmoid()

    def forward(self, x: SparseTensor) -> SparseTensor:
        y = global_avg(x.features, x.batch_index, x.batch_size)  # (B, C)
        y = self.sigmoid(self.conv(y.unsqueeze(1)).squeeze(1))
        return x.replace(x.features * y[x.batch_index])


class ECABasicBlock(nn.Module):
    """MinkowskiEngine's BasicBlock (3x3x3 conv, BN, ReLU, 3x3x3 conv, BN) with ECA before the add."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, downsample: nn.Module | None = None,
                 bn_momentum: float = 0.1):
        super().__init__()
        self.conv1 = Convolution(inplanes, planes, kernel_size=3)
        self.norm1 = BatchNorm(planes, momentum=bn_momentum)
        self.conv2 = Convolution(planes, planes, kernel_size=3)
        self.norm2 = BatchNorm(planes, momentum=bn_momentum)
        self.relu = ReLU(inplace=True)
        self.downsample = downsample
        self.eca = ECALayer(planes, gamma=2, b=1)

    def forward(self, x: SparseTensor) -> SparseTensor:
        out = self.relu(self.norm1(self.conv1(x)))
        out = self.eca(self.norm2(self.conv2(out)))
        residual = x if self.downsample is None else self.downsample(x)
        return self.relu(add(out, residual, inplace=True))


class MinkFPN(nn.Module):
    """MinkLoc3Dv2's backbone: four stride-2 stages, then top-down steps with 1x1x1 laterals."""

    def __init__(self, in_channels: int = 1, out_channels: int = 256, num_top_down: int = 2,
                 conv0_kernel_size: int = 5, layers=(1, 1, 1, 1), planes=(64, 128, 64, 32)):
        super().__init__()
        if len(layers) != len(planes) or not 0 <= num_top_down <= len(layers):
            raise ValueError("MinkFPN needs as many layers as planes and num_top_down <= stages")
        self.num_bottom_up = len(layers)
        self.num_top_down = num_top_down
        self.lateral_dim = out_channels
        self.convs = nn.ModuleList()
        self.bn = nn.ModuleList()
        self.blocks = nn.ModuleList()
        self.tconvs = nn.ModuleList()
        self.conv1x1 = nn.ModuleList()
        inplanes = planes[0]
        self.conv0 = Convolution(in_channels, inplanes, kernel_size=conv0_kernel_size)
        self.bn0 = BatchNorm(inplanes)
        for plane, layer in zip(planes, layers):
            self.convs.append(Convolution(inplanes, inplanes, kernel_size=2, stride=2))
            self.bn.append(BatchNorm(inplanes))
            self.blocks.append(make_layer(inplanes, plane, block=ECABasicBlock, blocks=layer))
            inplanes = plane
        for i in range(num_top_down):
            self.conv1x1.append(Convolution(planes[-1 - i], out_channels, kernel_size=1))
            self.tconvs.append(ConvolutionTranspose(out_channels, out_channels, kernel_size=2,
                                                    stride=2))
        if num_top_down < self.num_bottom_up:
            self.conv1x1.append(Convolution(planes[-1 - num_top_down], out_channels, kernel_size=1))
        else:
            self.conv1x1.append(Convolution(planes[0], out_channels, kernel_size=1))
        self.relu = ReLU(inplace=True)
        init_weights(self)

    def forward(self, x: SparseTensor) -> SparseTensor:
        feature_maps = []
        x = self.relu(self.bn0(self.conv0(x)))
        if self.num_top_down == self.num_bottom_up:
            feature_maps.append(x)
        for ndx, (conv, bn, block) in enumerate(zip(self.convs, self.bn, self.blocks)):
            x = block(self.relu(bn(conv(x))))
            if self.num_bottom_up - 1 - self.num_top_down <= ndx < len(self.convs) - 1:
                feature_maps.append(x)
        x = self.conv1x1[0](x)
        for ndx, tconv in enumerate(self.tconvs):
            x = add(tconv(x), self.conv1x1[ndx + 1](feature_maps[-ndx - 1]), inplace=True)
        return x


class PoolingWrapper(nn.Module):
    def __init__(self, in_dim: int = 256, output_dim: int = 256):
        super().__init__()
        self.in_dim = in_dim
        self.output_dim = output_dim
        self.pooling = GeM(input_dim=in_dim)

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return self.pooling(x)


class MinkLoc3Dv2(nn.Module):
    """MinkLoc(backbone=MinkFPN(planes 64-128-64-32, ECABasicBlock, 2 top-down), pooling=GeM)."""

    DESCRIPTOR = "global"

    def __init__(self, in_channels: int = 1, feature_size: int = 256):
        super().__init__()
        self.backbone = MinkFPN(in_channels, feature_size)
        self.pooling = PoolingWrapper(feature_size, feature_size)

    def descriptors(self, x: SparseTensor) -> dict[str, torch.Tensor]:
        return {"global": self.forward(x)}

    def forward(self, x: SparseTensor) -> torch.Tensor:
        return self.pooling(self.backbone(x))


class DescriptorOutputs(nn.Module):
    """The module a trainer optimises: a network's named descriptors that its loss needs.

    forward(batch) -> {name: (batch size, dim) tensor}; the network keeps its own parameter names
    (`net.` is only this wrapper's prefix), so `net.state_dict()` is the trained checkpoint.
    """

    def __init__(self, net: nn.Module, names: tuple[str, ...]):
        super().__init__()
        self.net = net
        self.names = names

    def forward(self, x: SparseTensor) -> dict[str, torch.Tensor]:
        found = self.net.descriptors(x)
        return {name: found[name] for name in self.names}


def build_network(name: str, cfg: Mapping[str, Any]) -> nn.Module:
    """The network of Minkowski-family method `name` for its config: keys `dim`, `descriptor`
    ("global": the full MinkUNeXt, "intermediate": MinkUNeXt-VINE's pruned network) and
    `second_descriptor`."""
    dim = int(cfg["dim"])
    if name == "minkloc3dv2":
        return MinkLoc3Dv2(feature_size=dim)
    if cfg["descriptor"] == "intermediate":
        return MinkUNeXtVINE(out_channels=dim)
    return MinkUNeXt(out_channels=dim, intermediate_head=cfg.get("second_descriptor") == "intermediate")


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
