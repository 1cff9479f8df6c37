"""A vinebench plugin of a learned method: `height_net`, a few thousand parameters that learn a
descriptor from a cloud's histogram of point heights by horizontal range.

The method, its entry and its training are here; the network is in `network.py`; the entry point
in pyproject.toml registers the entry. This module imports no torch (listing methods imports it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vinebench.methods.base import MethodEntry, MethodMeta
from vinebench.methods.learned import LearnedMethod
from vinebench.methods.training import Schedule, TrainSettings

HEIGHTS, RANGES, HIDDEN, DIM = 8, 8, 32, 16
PARAMS = HEIGHTS * RANGES * HIDDEN + HIDDEN + HIDDEN * DIM + DIM

META = MethodMeta(
    name="height_net", family="histogram", learned=True, dim=DIM, similarity="euclidean",
    params=PARAMS, description="Two linear layers on an 8 x 8 histogram of heights by range")


class HeightNetMethod(LearnedMethod):
    def __init__(self, config: dict):
        from vinebench_height_net.network import HeightNet

        super().__init__(META, config, lambda: HeightNet(HEIGHTS * RANGES, HIDDEN, DIM))

    def histograms(self, clouds: Sequence[np.ndarray],
                   augment: Sequence[Callable[[np.ndarray], np.ndarray]] | None = None):
        """(len(clouds), 64) float32 tensor: each cloud's share of points per (height, range)
        bin, its points in units of max_range (where `augment` applies, one callable a cloud)."""
        import torch

        c = self.config
        rows = np.zeros((len(clouds), HEIGHTS * RANGES), dtype=np.float32)
        for i, cloud in enumerate(clouds):
            xyz = cloud[:, :3] / c["max_range"]
            if augment is not None:
                xyz = augment[i](xyz)
            counts, _, _ = np.histogram2d(
                xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]), (HEIGHTS, RANGES),
                ((c["z_min"] / c["max_range"], c["z_max"] / c["max_range"]), (0.0, 1.0)))
            rows[i] = counts.reshape(-1) / max(len(cloud), 1)
        return torch.from_numpy(rows).to(self.device)

    def embed(self, clouds, progress=None) -> np.ndarray:
        import torch

        self.require_weights()
        out = np.empty((len(clouds), DIM), dtype=np.float32)
        with torch.inference_mode():
            for start in range(0, len(clouds), self.batch_size):
                chunk = clouds[start:start + self.batch_size]
                out[start:start + len(chunk)] = self.net(self.histograms(chunk)).cpu().numpy()
                if progress is not None:
                    progress(len(chunk))
        return out

    # ---- what vinebench.train needs (vinebench.methods.base.Trainable) -------------------------
    def training_module(self):
        from vinebench_height_net.network import Outputs

        return Outputs(self.net)

    def training_batch(self, clouds, augment=None):
        return self.histograms(clouds, augment)

    def training_loss(self, options, quadruplets=None):
        from vinebench.methods.losses import descriptor_loss

        if quadruplets is not None:
            raise ValueError("height_net trains on pair batches, not on quadruplet tuples")
        return descriptor_loss("tsap", "global", None, None, options)


# Its own recipes: `paper` (what `--recipe paper`, and `auto` on CUDA, train) and `cpu`; `smoke`
# is the shared pair schedule of vinebench.train.recipes with larger chunks.
TRAINING = {
    "paper": TrainSettings(epochs=8, batch_size=64, chunk=64, lr=1e-3, weight_decay=1e-4,
                           schedule=Schedule("multistep", (6,), 0.1)),
    "cpu": TrainSettings(epochs=3, batch_size=32, chunk=32, max_batches=8, lr=3e-3,
                         weight_decay=1e-4, schedule=Schedule("multistep", (2,), 0.1)),
    "smoke": {"chunk": 32},
}

ENTRY = MethodEntry(meta=META, factory=HeightNetMethod, training=TRAINING,
                    defaults={"device": "auto", "batch_size": 64, "threads": None,
                              "z_min": -3.0, "z_max": 5.0, "max_range": 60.0})
