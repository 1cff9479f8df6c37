"""Weights for tests of learned methods: the initial ones perturbed, with sane BatchNorm statistics."""

from __future__ import annotations

import torch


def load_perturbed(method, seed: int = 1):
    """Load the method's own state dict plus N(0, 0.05) noise on every float tensor; returns it."""
    g = torch.Generator().manual_seed(seed)
    state = {k: (v + 0.05 * torch.randn(v.shape, generator=g) if v.is_floating_point() else v)
             for k, v in method.state_dict().items()}
    method.load_state_dict(state)
    return method
