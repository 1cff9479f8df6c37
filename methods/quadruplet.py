"""The lazy quadruplet loss of PointNetVLAD and LPD-Net (Uy and Lee, CVPR 2018), as their code has it.

On squared Euclidean distances d(a, b) = |a - b|^2, per tuple (query q, positives p_1..P,
negatives n_1..N, one other negative o, a scan far from q and from every n_j):

    d+    = min_i d(q, p_i)                              the closest positive
    first = max_j [m1 + d+ - d(q, n_j)]_+                the hardest negative of the query
    other = max_j [m2 + d+ - d(n_j, o)]_+                the negatives against the other negative
    loss  = mean over tuples of first + mean over tuples of other

with margins m1 = 0.5 and m2 = 0.2. "Lazy": the maximum over the negatives, not their sum.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch

MARGIN1 = 0.5
MARGIN2 = 0.2


def lazy_quadruplet(query: torch.Tensor, positives: torch.Tensor, negatives: torch.Tensor,
                    other_negative: torch.Tensor, margin1: float = MARGIN1,
                    margin2: float = MARGIN2) -> torch.Tensor:
    """The mean lazy quadruplet loss of B tuples: query (B, D), positives (B, P, D), negatives
    (B, N, D), other_negative (B, D); a scalar tensor."""
    closest = ((positives - query[:, None]) ** 2).sum(dim=2).amin(dim=1, keepdim=True)  # (B, 1)
    to_query = ((negatives - query[:, None]) ** 2).sum(dim=2)                          # (B, N)
    to_other = ((negatives - other_negative[:, None]) ** 2).sum(dim=2)                 # (B, N)
    first = (margin1 + closest - to_query).clamp(min=0).amax(dim=1)
    other = (margin2 + closest - to_other).clamp(min=0).amax(dim=1)
    return first.mean() + other.mean()


def quadruplet_loss(positives: int, negatives: int, margin1: float = MARGIN1, margin2: float = MARGIN2
                    ) -> Callable[[Mapping[str, torch.Tensor], torch.Tensor, torch.Tensor], torch.Tensor]:
    """The trainer's loss for batches of whole tuples of 2 + positives + negatives elements (query,
    positives, negatives, other negative): the lazy quadruplet loss of the 'global' descriptors.
    The trainer's radius masks play no part: the tuples say who is positive and negative."""
    size = 2 + positives + negatives

    def loss(outputs: Mapping[str, torch.Tensor], _positives: torch.Tensor,
             _negatives: torch.Tensor) -> torch.Tensor:
        x = outputs["global"]
        if x.shape[0] % size:
            raise ValueError(f"a batch of {x.shape[0]} descriptors is not whole tuples of {size}")
        t = x.reshape(-1, size, x.shape[1])
        return lazy_quadruplet(t[:, 0], t[:, 1:1 + positives], t[:, 1 + positives:-1], t[:, -1],
                               margin1, margin2)

    return loss
