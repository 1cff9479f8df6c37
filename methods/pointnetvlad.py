"""`pointnetvlad`: PointNetVLAD (Uy and Lee, CVPR 2018) on 4,096 points per scan.

The network (vinebench.methods.pointnet_nets) keeps the PyTorch port's module names and weight
shapes (cattaneod/PointNetVlad-Pytorch), so its checkpoints load with `--weights PATH`. Each scan
becomes 4,096 points in [-1, 1] (vinebench.methods.pointsample: zero and 60 m range filters, voxel
grid toward 4,096 points, a seeded pick or pad, centred and scaled); the network's descriptor is
L2-normalised and ranked by Euclidean distance, as the original evaluation does. Embedding runs in
eval mode under torch.inference_mode, in batches of `batch_size` clouds.

`PointNetMethod` is shared with `lpdnet`, whose input adds ten local features per point. Both are
trainable (vinebench.methods.base.Trainable) as their code trains them: on quadruplet tuples
(vinebench.train.quadruplets) with the lazy quadruplet loss (vinebench.methods.quadruplet), without
augmentation, each scan's 4,096 points the same seeded choice as for embedding. Until weights are
loaded or trained the method refuses to embed. This module does not import torch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from vinebench.errors import DataError, VinebenchError
from vinebench.methods.base import MethodEntry, MethodMeta, Progress
from vinebench.methods.learned import LearnedMethod
from vinebench.methods.pointsample import PointSampling
from vinebench.methods.training import QuadrupletSettings, Schedule, TrainSettings

if TYPE_CHECKING:
    import torch

SAMPLING = PointSampling().as_config()
DEFAULTS = {"device": "auto", "batch_size": 8, "threads": None, **SAMPLING}


class PointNetMethod(LearnedMethod):
    """A network on a fixed number of points per cloud behind the Method interface.

    `config` keys: device, batch_size, threads (see LearnedMethod) and the sampling settings
    points, drop_zero, max_range, seed (see PointSampling).
    """

    def __init__(self, meta: MethodMeta, config: Mapping[str, Any], *, allow_untrained: bool = False):
        from vinebench.methods.pointnet_nets import build_network

        super().__init__(meta, config, lambda: build_network(meta.name),
                         allow_untrained=allow_untrained)
        self.sampling = PointSampling.from_config(self.config)

    def network_input(self, cloud: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """(points, channels) float32 network input of one scan; `rng` replaces the seeded pick."""
        return self.sampling(cloud, rng)

    # ---- training adapter --------------------------------------------------------------------
    def batch(self, clouds: Sequence[np.ndarray], augment: bool = False,
              rng: np.random.Generator | None = None) -> torch.Tensor:
        """(B, points, channels) float32 tensor on the method's device.

        augment=True draws each cloud's pick of points from `rng` (default: a generator seeded from
        torch's global one, so torch.manual_seed governs it) instead of the fixed seed; the
        original training code uses no other augmentation.
        """
        if augment and rng is None:
            import torch

            rng = np.random.default_rng(int(torch.randint(0, 2**62, (1,)).item()))
        return self._stack([self._input(i, c, rng if augment else None)
                            for i, c in enumerate(clouds)])

    def forward(self, batch: torch.Tensor) -> torch.Tensor:
        """(B, 256) L2-normalised descriptors of a `batch()` tensor, in the network's current mode."""
        return self.net(batch)

    # ---- training (vinebench.methods.base.Trainable) -------------------------------------------
    def training_module(self):
        from vinebench.methods.pointnet_nets import GlobalDescriptor

        return GlobalDescriptor(self.net)

    def training_batch(self, clouds: Sequence[np.ndarray], augment=None) -> torch.Tensor:
        """The (B, points, channels) input of the clouds, as embedding makes it."""
        if augment is not None:
            raise VinebenchError(f"{self.meta.name} trains without augmentation, as its code does: "
                                 "use a recipe with augment=False")
        return self.batch(clouds)

    def training_loss(self, options, quadruplets=None):
        """The lazy quadruplet loss of batches of whole tuples (laid out as
        vinebench.train.quadruplets makes them)."""
        from vinebench.methods.quadruplet import quadruplet_loss

        if quadruplets is None:
            raise VinebenchError(f"{self.meta.name} trains on quadruplet tuples: its recipe must "
                                 "give TrainSettings.quadruplets")
        return quadruplet_loss(quadruplets.positives, quadruplets.negatives)

    # ---- embedding ---------------------------------------------------------------------------
    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        self.require_weights()
        return self._embed(lambda i: self._input(i, clouds[i]), len(clouds), progress)

    def embed_inputs(self, inputs: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        """Descriptors of the clouds' network inputs (`network_input`)."""
        self.require_weights()
        return self._embed(lambda i: inputs[i], len(inputs), progress)

    def _embed(self, input_of, n: int, progress: Progress | None) -> np.ndarray:
        import torch

        out = np.empty((n, self.meta.dim), dtype=np.float32)
        training = self.net.training
        self.net.eval()
        try:
            with torch.inference_mode():
                for start in range(0, n, self.batch_size):
                    stop = min(n, start + self.batch_size)
                    x = self._stack([input_of(i) for i in range(start, stop)])
                    out[start:stop] = self.forward(x).float().cpu().numpy()
                    if progress is not None:
                        progress(stop - start)
        finally:
            self.net.train(training)
        return out

    def _input(self, i: int, cloud: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        try:
            return self.network_input(cloud, rng)
        except DataError as exc:
            raise DataError(f"{self.meta.name}, cloud {i}: {exc}") from None

    def _stack(self, inputs: list[np.ndarray]) -> torch.Tensor:
        import torch

        if not inputs:
            raise VinebenchError(f"{self.meta.name}: a batch needs at least one cloud")
        return torch.from_numpy(np.stack(inputs)).to(self.device)


META = MethodMeta(
    name="pointnetvlad", family="pointnet", learned=True, dim=256, similarity="euclidean",
    input_kind="points4096", params=19_779_145,
    citation="Uy and Lee, PointNetVLAD: Deep Point Cloud Based Retrieval for Large-Scale Place "
             "Recognition, CVPR 2018",
    description="PointNet with input and feature T-Nets, NetVLAD 64 x 1,024-D, FC 256, gating, "
                "L2; 4,096 points",
)


# The code's training: batches of 2 tuples of a query, 2 positives, 18 negatives and another
# negative, 20 epochs, Adam 5e-5 x 0.9 every 5 epochs down to 1e-5, no weight decay, hard
# negatives mined from cached embeddings.
_TUPLES = QuadrupletSettings()
PAPER_TRAINING = TrainSettings(epochs=20, batch_size=2 * _TUPLES.size, chunk=2 * _TUPLES.size,
                               schedule=Schedule("step", gamma=0.9, every=5, floor=1e-5), lr=5e-5,
                               weight_decay=0.0, augment=False, quadruplets=_TUPLES)


def point_entry(meta: MethodMeta, method: type[PointNetMethod],
                training: dict[str, Any]) -> MethodEntry:
    """The registry entry of a point network: `method(meta, config)` with the shared defaults."""
    def factory(config: dict[str, Any]) -> PointNetMethod:
        return method(meta, config)

    factory.__name__ = f"build_{meta.name}"
    return MethodEntry(meta=meta, factory=factory, defaults=dict(DEFAULTS), training=training)


ENTRY = point_entry(META, PointNetMethod, {"paper": PAPER_TRAINING})
