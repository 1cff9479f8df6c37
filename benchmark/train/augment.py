"""Training augmentation of the Minkowski family (docs/reference.md section 1), in normalised units.

Per cloud, in this order: jitter N(0, 0.001) clipped at +-0.002 per coordinate; removal of a random
share U(0, 0.1) of the points; one random translation 0.01 * N(0, 1) per axis; with p 0.4, removal
of the points inside a random vertical block whose footprint covers U(0.02, 0.33) of the cloud's
x-y bounding box, aspect ratio U(0.3, 3.3). Per batch (the same for every cloud of a batch): a
rotation about z uniform in +-5 degrees, then a flip of x (p 0.25) or else of y (p 0.25).
Validation and evaluation clouds are never augmented.

Removed points are dropped; the seed moves them to the origin instead (so that its tensors keep
their size), which adds one voxel at the normalised origin.

Every random draw comes from a generator seeded by (seed, epoch, step) for the batch transform and
(seed, epoch, step, position in the batch) for a cloud: an augmented batch does not depend on which
process embeds which cloud, nor on anything drawn before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AUGMENT_STREAM = 2  # distinguishes the augmentation's random streams from the sampler's

JITTER_SIGMA, JITTER_CLIP = 0.001, 0.002
REMOVE_RATIO = (0.0, 0.1)
TRANSLATION_SIGMA = 0.01
BLOCK_P, BLOCK_SCALE, BLOCK_RATIO = 0.4, (0.02, 0.33), (0.3, 3.3)
ROTATION_DEG = 5.0
FLIP_X, FLIP_Y = 0.25, 0.25


@dataclass(frozen=True)
class BatchTransform:
    """The rotation and flip shared by all clouds of a batch."""

    angle: float   # radians
    flip: int      # -1 none, 0 flip x, 1 flip y

    @classmethod
    def draw(cls, rng: np.random.Generator) -> BatchTransform:
        angle = math.radians(ROTATION_DEG) * 2.0 * (rng.random() - 0.5)
        r = rng.random()
        flip = 0 if r <= FLIP_X else (1 if r <= FLIP_X + FLIP_Y else -1)
        return cls(angle, flip)

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out = xyz @ rot  # row vectors times R, as the seed
        if self.flip >= 0:
            out[:, self.flip] = -out[:, self.flip]
        return out


class CloudAugmentation:
    """The augmentation of one cloud of a batch: its own draws, then the batch's transform."""

    def __init__(self, rng: np.random.Generator, batch: BatchTransform):
        self.rng = rng
        self.batch = batch

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        xyz = np.array(xyz, dtype=np.float64).reshape(-1, 3)
        rng = self.rng
        if len(xyz):
            xyz += np.clip(rng.normal(0.0, JITTER_SIGMA, xyz.shape), -JITTER_CLIP, JITTER_CLIP)
            n_remove = int(len(xyz) * rng.uniform(*REMOVE_RATIO))
            if n_remove:
                xyz = np.delete(xyz, rng.choice(len(xyz), size=n_remove, replace=False), axis=0)
            xyz += TRANSLATION_SIGMA * rng.standard_normal((1, 3))
            if rng.random() < BLOCK_P:
                xyz = xyz[~self._block(xyz, rng)]
        return self.batch(xyz)

    @staticmethod
    def _block(xyz: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Points inside a random fronto-parallel block (MinkLoc3Dv2's RemoveRandomBlock)."""
        lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
        span = hi - lo
        area = rng.uniform(*BLOCK_SCALE) * span[0] * span[1]
        aspect = rng.uniform(*BLOCK_RATIO)
        h, w = math.sqrt(area * aspect), math.sqrt(area / aspect)
        x0 = lo[0] + rng.uniform(0.0, 1.0) * (span[0] - w)
        y0 = lo[1] + rng.uniform(0.0, 1.0) * (span[1] - h)
        x, y = xyz[:, 0], xyz[:, 1]
        return (x0 < x) & (x < x0 + w) & (y0 < y) & (y < y0 + h)


def batch_augmentations(seed: int, epoch: int, step: int, positions: list[int] | range
                        ) -> list[CloudAugmentation]:
    """The augmentations of the clouds at `positions` of batch `step` of `epoch`."""
    batch = BatchTransform.draw(np.random.default_rng([seed, AUGMENT_STREAM, epoch, step]))
    return [CloudAugmentation(np.random.default_rng([seed, AUGMENT_STREAM, epoch, step, 1, p]), batch)
            for p in positions]
