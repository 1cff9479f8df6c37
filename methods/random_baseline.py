"""`random`: descriptors drawn from a generator seeded by each cloud's content.

A floor for every other method, and exact expected numbers for tests: the same cloud always gets
the same descriptor, and different clouds get independent ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vinebench.hashing import array_hash
from vinebench.methods.base import MethodEntry, MethodMeta, Progress, embed_each

META = MethodMeta(
    name="random", family="baseline", learned=False, dim=32, similarity="euclidean",
    description="Content-seeded random descriptors: the floor any method must beat",
)


class RandomDescriptor:
    meta = META

    def __init__(self, config: dict[str, Any]):
        self.config = dict(config)
        self.dim = int(config["dim"])

    def describe(self, cloud: np.ndarray) -> np.ndarray:
        cloud = np.ascontiguousarray(cloud, dtype=np.float32)
        seed = int(array_hash(cloud, 16), 16) ^ int(self.config["seed"])
        return np.random.default_rng(seed).standard_normal(self.dim).astype(np.float32)

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        return embed_each(self.describe, clouds, self.dim, progress)


ENTRY = MethodEntry(meta=META, factory=RandomDescriptor, defaults={"dim": 32, "seed": 0})
