"""A test method whose descriptor is the first point's (x, y): with clouds made to hold each scan's
position, it ranks the database exactly by distance, so every expected number is known."""

import numpy as np

from vinebench.methods.base import MethodEntry, MethodMeta

META = MethodMeta(name="xy_oracle", family="test", learned=False, dim=2, similarity="euclidean",
                  nested_dims=(1, 2), description="first point's x, y")


class XYOracle:
    meta = META

    def __init__(self, config):
        self.config = dict(config)

    def embed(self, clouds, progress=None):
        return np.array([c[0, :2] for c in clouds], dtype=np.float32).reshape(len(clouds), 2)


ENTRY = MethodEntry(meta=META, factory=XYOracle)
