"""The sparse tensor: features on the voxels of one coordinate set."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from vinebench.nn.coords import CoordinateManager, CoordinateSet


class SparseTensor:
    """Features (N, C) on the N voxels of a coordinate set at one tensor stride.

    Rows follow the coordinate set's order (sorted by batch, then x, y, z). All tensors derived from
    one input share its CoordinateManager, and with it the cached kernel maps.
    """

    __slots__ = ("features", "manager", "cset")

    def __init__(self, features: torch.Tensor, manager: CoordinateManager, cset: CoordinateSet):
        if features.dim() != 2 or features.shape[0] != len(cset):
            raise ValueError(f"features must be ({len(cset)}, C), not {tuple(features.shape)}")
        self.features = features
        self.manager = manager
        self.cset = cset

    # ---- construction ------------------------------------------------------------------------
    @classmethod
    def from_coordinates(cls, coordinates: torch.Tensor, features: torch.Tensor,
                         batch_size: int | None = None, stride: int = 1) -> SparseTensor:
        """A tensor from unique (N, 1 + D) integer coordinates (batch, x, y, z) and (N, C) features.

        Coordinates must be multiples of `stride`. Rows are reordered into the coordinate set's
        order; `manager.input_order` gives the permutation applied.
        """
        if features.shape[0] != coordinates.shape[0]:
            raise ValueError("coordinates and features must have the same number of rows")
        coordinates = coordinates.to(device=features.device)
        if stride > 1 and bool((torch.remainder(coordinates[:, 1:], stride) != 0).any()):
            raise ValueError(f"coordinates at tensor stride {stride} must be multiples of it")
        manager = CoordinateManager(coordinates, batch_size=batch_size, stride=stride)
        return cls(features[manager.input_order], manager, manager.coordinate_set(stride))

    @classmethod
    def from_voxels(cls, voxels: Sequence[np.ndarray | torch.Tensor], device: torch.device | str = "cpu",
                    dtype: torch.dtype = torch.float32) -> SparseTensor:
        """A batch from one (M_i, D) integer voxel array per item, every feature the constant 1."""
        parts = []
        for b, v in enumerate(voxels):
            v = torch.as_tensor(np.asarray(v) if not isinstance(v, torch.Tensor) else v)
            v = v.to(torch.int64).reshape(-1, v.shape[-1] if v.dim() else 3)
            parts.append(torch.cat([torch.full((v.shape[0], 1), b, dtype=torch.int64), v], 1))
        coords = torch.cat(parts) if parts else torch.empty((0, 4), dtype=torch.int64)
        coords = coords.to(device)
        feats = torch.ones((coords.shape[0], 1), dtype=dtype, device=device)
        return cls.from_coordinates(coords, feats, batch_size=len(voxels))

    # ---- views -------------------------------------------------------------------------------
    @property
    def F(self) -> torch.Tensor:
        return self.features

    @property
    def C(self) -> torch.Tensor:
        return self.cset.coordinates

    @property
    def coordinates(self) -> torch.Tensor:
        return self.cset.coordinates

    @property
    def stride(self) -> int:
        return self.cset.stride

    @property
    def batch_size(self) -> int:
        return self.manager.batch_size

    @property
    def batch_index(self) -> torch.Tensor:
        return self.cset.batch_index

    def __len__(self) -> int:
        return len(self.cset)

    def replace(self, features: torch.Tensor) -> SparseTensor:
        """The same voxels with other features."""
        return SparseTensor(features, self.manager, self.cset)

    def same_voxels(self, other: SparseTensor) -> bool:
        return self.manager is other.manager and self.cset is other.cset

    def _check_same(self, other: SparseTensor, what: str) -> None:
        if not self.same_voxels(other):
            raise ValueError(f"{what} needs two tensors on the same voxels "
                             f"(tensor strides {self.stride} and {other.stride})")

    def __add__(self, other: SparseTensor) -> SparseTensor:
        self._check_same(other, "adding")
        return self.replace(self.features + other.features)

    def __mul__(self, other: SparseTensor) -> SparseTensor:
        self._check_same(other, "multiplying")
        return self.replace(self.features * other.features)

    def __repr__(self) -> str:
        return (f"SparseTensor(voxels={len(self)}, channels={self.features.shape[1]}, "
                f"stride={self.stride}, batch={self.batch_size}, device={self.features.device})")


def cat(*tensors: SparseTensor) -> SparseTensor:
    """Features of tensors on the same voxels, concatenated along channels (like ME.cat)."""
    if not tensors:
        raise ValueError("cat needs at least one tensor")
    first = tensors[0]
    for t in tensors[1:]:
        first._check_same(t, "cat")
    return first.replace(torch.cat([t.features for t in tensors], 1))
