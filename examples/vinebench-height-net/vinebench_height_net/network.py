"""The network of `height_net`: two linear layers on a cloud's height-by-range histogram."""

from __future__ import annotations

import torch
from torch import nn


class HeightNet(nn.Module):
    """(B, bins) histograms -> (B, dim) L2-normalised descriptors."""

    def __init__(self, bins: int, hidden: int, dim: int):
        super().__init__()
        self.layers = nn.Sequential(nn.Linear(bins, hidden), nn.ReLU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.layers(x), dim=1)


class Outputs(nn.Module):
    """What the trainer's loss reads: {'global': descriptors}, sharing the network's weights."""

    def __init__(self, net: HeightNet):
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"global": self.net(x)}
