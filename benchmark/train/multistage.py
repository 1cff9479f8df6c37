"""Multistage backprop (Revaud et al., as MinkLoc3Dv2 trains): memory that does not grow with the
batch.

1. embed the batch chunk by chunk without gradients (training mode);
2. compute the loss on the whole batch's descriptors and its gradient with respect to them;
3. embed each chunk again, with gradients, and backpropagate its slice of that gradient; the
   parameter gradients add up to those of the loss.

Only one chunk's graph exists at a time. Under DistributedDataParallel each rank embeds its own
chunks (vinebench.train.sampler.shard), the descriptors are gathered so that every rank computes the
same loss on the whole batch, and each rank backpropagates the gradient slices of its chunks; the
gradient is scaled by the world size because DDP averages what the ranks add up. A rank without a
chunk of a small batch backpropagates zeros through chunk 0, as DDP needs every rank in the
reduction. The statistics of vinebench.nn BatchNorm layers (the sparse networks') are recorded for
every pass, both stages as in MinkLoc3Dv2's training (vinebench.nn.batchstats), and applied
afterwards in single-process order, stage-1 passes first: all ranks then hold the running
statistics one process would have. Plain torch BatchNorm layers (the point networks', trained
without multistage backprop in their code) keep theirs through stage 1, so that the gradient passes
update them once per chunk, as one forward pass per batch does when the chunk is the batch.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from typing import Any

import torch
from torch import nn

from vinebench.nn import batchstats
from vinebench.train.distributed import Group
from vinebench.train.sampler import shard

Pass = tuple[tuple[int, int], torch.Tensor]  # ((stage, chunk), packed statistics)


def batchnorm_layers(module: nn.Module) -> list[nn.Module]:
    from vinebench.nn import BatchNorm

    return [m for m in module.modules() if isinstance(m, BatchNorm)]


def multistage_step(module: nn.Module, forward: Callable[[Any], Mapping[str, torch.Tensor]],
                    make_input: Callable[[int], Any], slices: Sequence[slice],
                    loss_fn: Callable[[Mapping[str, torch.Tensor], torch.Tensor, torch.Tensor],
                                      torch.Tensor],
                    positives: torch.Tensor, negatives: torch.Tensor, group: Group = Group(),
                    no_sync: Callable[[], Any] | None = None) -> float:
    """Accumulate the gradient of the loss of one batch into the parameters; returns the loss.

    `module` runs the no-gradient passes and `forward` (the DDP wrapper, or `module` itself) the
    gradient ones; `make_input(j)` builds chunk j (of `slices`) afresh each time it is called;
    `no_sync` is DDP's no_sync, entered for every gradient pass of a rank but its last. BatchNorm
    running statistics are updated once the step's passes are done.
    """
    layers = batchnorm_layers(module)
    mine = shard(len(slices), group.rank, group.world)
    work: list[int | None] = list(mine) or [None]
    passes: list[Pass] = []

    # Stage 1: descriptors of this rank's chunks, no graph.
    local: dict[str, list[torch.Tensor]] = {}
    with torch.no_grad(), _running_statistics_kept(module, layers):
        for j in work:
            with batchstats.recording() as log:
                out = module(make_input(0 if j is None else j))
            for name, value in out.items():
                local.setdefault(name, []).append(value if j is not None else value[:0])
            if j is not None:
                passes.append(((0, j), batchstats.pack(log, layers)))
    names = list(local)
    full = {name: _gather(torch.cat(local[name]), slices, group) for name in names}

    # Stage 2: the loss on the whole batch and its gradient with respect to the descriptors.
    leaves = {name: value.detach().clone().requires_grad_(True) for name, value in full.items()}
    with torch.enable_grad():
        loss = loss_fn(leaves, positives, negatives)
        grads = torch.autograd.grad(loss, [leaves[n] for n in names], allow_unused=True)
    grads = [torch.zeros_like(leaves[n]) if g is None else g * group.world
             for n, g in zip(names, grads)]

    # Stage 3: each chunk again, with its graph, backpropagating its slice of the gradient.
    for i, j in enumerate(work):
        last = i == len(work) - 1
        context = no_sync() if (no_sync is not None and not last) else nullcontext()
        with context, batchstats.recording() as log, torch.enable_grad():
            out = forward(make_input(0 if j is None else j))
            tensors = [out[n] for n in names]
            slices_of = [g[slices[j]] if j is not None else torch.zeros_like(t)
                         for g, t in zip(grads, tensors)]
            torch.autograd.backward(tensors, slices_of)
        if j is not None:
            passes.append(((1, j), batchstats.pack(log, layers)))

    apply_batch_statistics(passes, layers, len(slices), group)
    return float(loss.detach())


@contextmanager
def _running_statistics_kept(module: nn.Module, layers: Sequence[nn.Module]) -> Iterator[None]:
    """Plain torch BatchNorm layers (the point networks') keep their running statistics through
    the block, so that only the gradient passes update them, once per chunk, as plain training
    would; vinebench.nn.BatchNorm layers are handled by batchstats instead."""
    recorded = {id(layer.bn) for layer in layers}
    plain = [m for m in module.modules()
             if isinstance(m, nn.modules.batchnorm._BatchNorm) and id(m) not in recorded]
    saved = [[b.clone() for b in m.buffers()] for m in plain]
    try:
        yield
    finally:
        with torch.no_grad():
            for m, buffers in zip(plain, saved):
                for b, old in zip(m.buffers(), buffers):
                    b.copy_(old)


def _gather(local: torch.Tensor, slices: Sequence[slice], group: Group) -> torch.Tensor:
    """The whole batch's rows, in batch order, from every rank's rows of its chunks."""
    owners = [shard(len(slices), r, group.world) for r in range(group.world)]
    counts = [sum(slices[j].stop - slices[j].start for j in own) for own in owners]
    parts = group.all_gather_rows(local, counts)
    full = local.new_empty((slices[-1].stop, *local.shape[1:]))
    for own, part in zip(owners, parts):
        at = 0
        for j in own:
            size = slices[j].stop - slices[j].start
            full[slices[j]] = part[at:at + size]
            at += size
    return full


def apply_batch_statistics(passes: Sequence[Pass], layers: Sequence[nn.Module], n_chunks: int,
                           group: Group) -> None:
    """Apply every rank's recorded passes, ordered by (stage, chunk)."""
    if not layers:
        return
    width = batchstats.packed_size(layers)
    device = layers[0].bn.running_mean.device
    rows = [torch.cat([torch.tensor([float(s), float(j)], device=device), p.to(device)])
            for (s, j), p in passes]
    local = torch.stack(rows) if rows else torch.zeros((0, width + 2), device=device)
    counts = [2 * len(shard(n_chunks, r, group.world)) for r in range(group.world)]
    everything = torch.cat(group.all_gather_rows(local, counts))
    order = sorted(range(everything.shape[0]),
                   key=lambda i: (float(everything[i, 0]), float(everything[i, 1])))
    for i in order:
        batchstats.apply_packed(everything[i, 2:], layers)
