"""A vinebench plugin: a method and a protocol, registered through entry points."""

from __future__ import annotations

import dataclasses

import numpy as np

from vinebench.methods.base import MethodEntry, MethodMeta
from vinebench.protocols.catalogue import tempo_livox_zones

META = MethodMeta(
    name="height_histogram", family="histogram", learned=False, dim=32, similarity="cosine",
    description="Histogram of point heights (16 bins) and horizontal ranges (16 bins)",
)


class HeightHistogram:
    meta = META

    def __init__(self, config: dict):
        self.config = dict(config)

    def embed(self, clouds, progress=None) -> np.ndarray:
        out = np.zeros((len(clouds), 32), dtype=np.float32)
        for i, cloud in enumerate(clouds):
            z = np.clip(cloud[:, 2], self.config["z_min"], self.config["z_max"] - 1e-6)
            r = np.minimum(np.hypot(cloud[:, 0], cloud[:, 1]), self.config["max_range"] - 1e-6)
            out[i, :16] = np.histogram(z, 16, (self.config["z_min"], self.config["z_max"]))[0]
            out[i, 16:] = np.histogram(r, 16, (0.0, self.config["max_range"]))[0]
            if progress:
                progress(1)
        return out


ENTRY = MethodEntry(meta=META, factory=HeightHistogram,
                    defaults={"z_min": -3.0, "z_max": 5.0, "max_range": 60.0})

CIRCLE_ZONES = dataclasses.replace(tempo_livox_zones, name="tempo_livox_zones_circles",
                                   shape="circle", description="tempo_livox_zones with round zones")
