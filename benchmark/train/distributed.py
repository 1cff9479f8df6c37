"""Training on several processes: `torchrun --nproc_per_node N -m vinebench train ...`.

torchrun sets WORLD_SIZE, RANK and LOCAL_RANK; `process_group(device)` then joins the process group
(gloo on CPU, NCCL on CUDA). Every rank builds the same batches, embeds its share of each batch's
chunks, and the ranks exchange descriptors and BatchNorm statistics with `all_gather_rows`.
A single process is a group of one, and every exchange is then the identity.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from vinebench.errors import VinebenchError


@dataclass(frozen=True)
class Group:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1

    def all_gather_rows(self, local: torch.Tensor, counts: Sequence[int]) -> list[torch.Tensor]:
        """Every rank's tensor of counts[rank] rows (same trailing shape and dtype), on every rank."""
        if len(counts) != self.world or local.shape[0] != counts[self.rank]:
            raise ValueError(f"rank {self.rank} holds {local.shape[0]} rows, counts say {list(counts)}")
        if not self.distributed:
            return [local]
        rows = max(counts)
        if rows == 0:
            return [local[:0] for _ in counts]
        padded = local.new_zeros((rows, *local.shape[1:]))
        padded[:local.shape[0]] = local
        buffers = [torch.empty_like(padded) for _ in counts]
        torch.distributed.all_gather(buffers, padded)
        return [b[:c] for b, c in zip(buffers, counts)]

    def barrier(self) -> None:
        if self.distributed:
            torch.distributed.barrier()


def launched_world() -> int:
    """The number of processes torchrun started (1 when run directly)."""
    try:
        return int(os.environ.get("WORLD_SIZE", "1"))
    except ValueError:
        raise VinebenchError(f"WORLD_SIZE={os.environ['WORLD_SIZE']!r} is not a number") from None


def local_device(device: str) -> str:
    """Under torchrun with CUDA, each rank uses the GPU of its LOCAL_RANK."""
    if launched_world() > 1 and device.startswith("cuda"):
        return f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    return device


def process_group(device: torch.device) -> Group:
    """Join torchrun's process group (once) and return this process's place in it."""
    world = launched_world()
    if world <= 1:
        return Group()
    if not torch.distributed.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        torch.distributed.init_process_group(backend=backend)
    return Group(torch.distributed.get_rank(), torch.distributed.get_world_size())


def leave(group: Group) -> None:
    if group.distributed and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
