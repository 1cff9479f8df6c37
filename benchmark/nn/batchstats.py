"""BatchNorm running statistics, recorded per forward pass and applied later in a chosen order.

Inside `recording()`, a BatchNorm layer in training mode normalises with the statistics of its batch
as usual, but leaves its running mean and variance alone and appends its batch mean and unbiased
variance to the log instead. `pack` turns the log of one forward pass into one flat tensor, and
`apply_packed` makes the momentum updates that pass would have made. Processes that each ran part
of a batch's forward passes can exchange the packed passes and apply all of them in the order one
process would have run them, so every process ends with the running statistics of a single-process
run.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar

import torch
from torch import nn

Entry = tuple[nn.Module, torch.Tensor, torch.Tensor]
_LOG: ContextVar[list[Entry] | None] = ContextVar("vinebench_batch_statistics", default=None)


def active_log() -> list[Entry] | None:
    """The log BatchNorm layers append to, or None outside `recording()`."""
    return _LOG.get()


@contextmanager
def recording() -> Iterator[list[Entry]]:
    log: list[Entry] = []
    token = _LOG.set(log)
    try:
        yield log
    finally:
        _LOG.reset(token)


def _bn(layer: nn.Module) -> nn.BatchNorm1d:
    return getattr(layer, "bn", layer)


def packed_size(layers: Sequence[nn.Module]) -> int:
    return sum(1 + 2 * _bn(layer).num_features for layer in layers)


def pack(log: Sequence[Entry], layers: Sequence[nn.Module]) -> torch.Tensor:
    """One forward pass as [called, mean, var] per layer of `layers`; called is 0 or 1."""
    seen = {id(layer): (mean, var) for layer, mean, var in log}
    if len(seen) != len(log):
        raise ValueError("a BatchNorm layer ran twice in one recorded forward pass")
    parts = []
    for layer in layers:
        c = _bn(layer).num_features
        if id(layer) in seen:
            mean, var = seen[id(layer)]
            parts += [mean.new_ones(1), mean.reshape(c), var.reshape(c)]
        else:
            z = _bn(layer).running_mean.new_zeros(1 + 2 * c)
            parts.append(z)
    return torch.cat(parts) if parts else torch.zeros(0)


@torch.no_grad()
def apply_packed(flat: torch.Tensor, layers: Sequence[nn.Module]) -> None:
    """The running-statistics updates of one packed forward pass."""
    if flat.numel() != packed_size(layers):
        raise ValueError(f"packed statistics have {flat.numel()} values, the layers "
                         f"{packed_size(layers)}")
    at = 0
    for layer in layers:
        bn = _bn(layer)
        c = bn.num_features
        called, mean, var = flat[at], flat[at + 1:at + 1 + c], flat[at + 1 + c:at + 1 + 2 * c]
        at += 1 + 2 * c
        if float(called) == 0.0:
            continue
        m = bn.momentum
        bn.running_mean.mul_(1.0 - m).add_(mean.to(bn.running_mean), alpha=m)
        bn.running_var.mul_(1.0 - m).add_(var.to(bn.running_var), alpha=m)
        bn.num_batches_tracked.add_(1)
