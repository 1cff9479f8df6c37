"""A vinebench plugin: a method and a protocol, registered through entry points."""

from __future__ import annotations

import dataclasses

import numpy as np

from vinebench.methods.base import MethodEntry, MethodMeta, embed_each
from vinebench.protocols.catalogue import tempo_livox_zones

META = MethodMeta(
    name="height_histogram", family="histogram", learned=False, dim=32, similarity="cosine",
    description="Histogram of point heights (16 bins) and horizontal ranges (16 bins)",
)


class HeightHistogram:
    meta = META

    def __init__(self, config: dict):
        self.config = dict(config)

    def describe(self, cloud: np.ndarray) -> np.ndarray:
        c = self.config
        z = np.clip(cloud[:, 2], c["z_min"], c["z_max"] - 1e-6)
        r = np.minimum(np.hypot(cloud[:, 0], cloud[:, 1]), c["max_range"] - 1e-6)
        return np.r_[np.histogram(z, 16, (c["z_min"], c["z_max"]))[0],
                     np.histogram(r, 16, (0.0, c["max_range"]))[0]]

    def embed(self, clouds, progress=None) -> np.ndarray:
        return embed_each(self.describe, clouds, 32, progress)


ENTRY = MethodEntry(meta=META, factory=HeightHistogram,
                    defaults={"z_min": -3.0, "z_max": 5.0, "max_range": 60.0})

CIRCLE_ZONES = dataclasses.replace(tempo_livox_zones, name="tempo_livox_zones_circles",
                                   shape="circle", description="tempo_livox_zones with round zones")
