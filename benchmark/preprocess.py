"""Point-cloud preprocessing of the Minkowski-family methods (docs/reference.md section 1), as settings.

Steps, in order, each a setting so that ablations can vary it:
1. `drop_zero`: drop a point when any of x, y, z is exactly 0 (intensity plays no part);
2. `max_range`: keep points with horizontal range sqrt(x^2 + y^2) < max_range metres (strict;
   None keeps all);
3. `normalise`: subtract the per-axis centroid of the kept points, then divide by `scale`;
4. `quantization_size`: voxel coordinates floor(p / size) of the (normalised) points, unique.

The arithmetic mirrors the seed: filtering and normalisation in float64, quantisation of the float32
result by a float32 division and a floor (as MinkowskiEngine's sparse_quantize does on a float32
tensor). Each voxel's input feature is the constant 1, which the networks supply themselves.
Training augmentation lives elsewhere (vinebench.train).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from vinebench.errors import DataError


@dataclass(frozen=True)
class Preprocessing:
    drop_zero: bool = True
    max_range: float | None = 60.0
    normalise: bool = True
    scale: float = 60.0
    quantization_size: float = 0.01

    def __post_init__(self) -> None:
        if not self.quantization_size > 0:
            raise DataError(f"quantization_size must be positive, not {self.quantization_size}")
        if self.normalise and not self.scale > 0:
            raise DataError(f"the normalisation scale must be positive, not {self.scale}")
        if self.max_range is not None and not self.max_range > 0:
            raise DataError(f"max_range must be positive or None, not {self.max_range}")

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> Preprocessing:
        """The settings named in a method config (other keys are ignored)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in config.items() if k in names})

    def as_config(self) -> dict[str, Any]:
        return asdict(self)

    # ---- steps -------------------------------------------------------------------------------
    def filter(self, cloud: np.ndarray) -> np.ndarray:
        """(M, 3) float64 xyz of the points kept by the zero and range filters."""
        cloud = np.asarray(cloud)
        if cloud.ndim != 2 or cloud.shape[1] < 3:
            raise DataError(f"a cloud must be an (N, 3+) array of x, y, z[, ...], "
                            f"not shape {cloud.shape}")
        xyz = cloud[:, :3].astype(np.float64)
        keep = np.isfinite(xyz).all(1)
        if self.drop_zero:
            keep &= (xyz != 0).all(1)
        if self.max_range is not None:
            keep &= xyz[:, 0] ** 2 + xyz[:, 1] ** 2 < float(self.max_range) ** 2
        return xyz[keep]

    def normalised(self, xyz: np.ndarray) -> np.ndarray:
        if not self.normalise or len(xyz) == 0:
            return xyz
        return (xyz - xyz.mean(axis=0)) / float(self.scale)

    def quantise(self, xyz: np.ndarray) -> np.ndarray:
        """(K, 3) int32 unique voxel coordinates, sorted lexicographically (x, then y, then z)."""
        if len(xyz) == 0:
            return np.empty((0, 3), dtype=np.int32)
        p = np.asarray(xyz, dtype=np.float32)
        v = np.floor(p / np.float32(self.quantization_size))
        if not np.isfinite(v).all() or np.abs(v).max() >= 2**20:
            raise DataError("voxel coordinates overflow: check the cloud's units and the "
                            "quantization_size")
        v = v.astype(np.int64)
        lo = v.min(axis=0)
        rel = v - lo
        size = rel.max(axis=0) + 1
        # One int64 key per voxel in lexicographic (x, y, z) order: unique on 1-D keys is far
        # faster than np.unique(axis=0).
        keys = np.unique((rel[:, 0] * size[1] + rel[:, 1]) * size[2] + rel[:, 2])
        out = np.empty((len(keys), 3), dtype=np.int64)
        out[:, 2] = keys % size[2]
        rest = keys // size[2]
        out[:, 1] = rest % size[1]
        out[:, 0] = rest // size[1]
        return (out + lo).astype(np.int32)

    def __call__(self, cloud: np.ndarray) -> np.ndarray:
        """Voxel coordinates (K, 3) int32 of one cloud."""
        return self.quantise(self.normalised(self.filter(cloud)))


def voxelise(cloud: np.ndarray, config: Mapping[str, Any] | None = None) -> np.ndarray:
    """Voxel coordinates of `cloud` under the preprocessing settings in `config` (defaults if None)."""
    return Preprocessing.from_config(config or {})(cloud)
