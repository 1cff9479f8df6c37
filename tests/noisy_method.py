"""A test method whose embedding trips the libraries' warnings: a numpy RuntimeWarning (log of
zero) and a torch UserWarning (a tensor over a read-only array)."""

import numpy as np

from vinebench.methods.base import MethodEntry, MethodMeta

META = MethodMeta(name="noisy", family="test", learned=False, dim=2, similarity="euclidean",
                  description="the first point's x, y, after some noisy arithmetic")


class Noisy:
    meta = META

    def __init__(self, config):
        self.config = dict(config)

    def embed(self, clouds, progress=None):
        import torch

        frozen = np.zeros(3, np.float32)
        frozen.flags.writeable = False
        torch.from_numpy(frozen)          # UserWarning: the array is not writable
        np.log(np.zeros(1))                # RuntimeWarning: divide by zero
        return np.array([c[0, :2] for c in clouds], dtype=np.float32).reshape(len(clouds), 2)


ENTRY = MethodEntry(meta=META, factory=Noisy)
