"""`minkunext`, `minkunext_vine`, `minkloc3dv2`: sparse-convolution networks of the Minkowski family.

The networks (vinebench.methods.minkowski_nets) run on vinebench's own sparse engine (vinebench.nn)
and keep the seed repositories' parameter names and MinkowskiEngine's weight shapes, so checkpoints
saved by the seed code load with `--weights PATH`. This module does not import torch: the factory
does, when a network is built.

Each cloud is preprocessed as REFERENCE section 1 describes (zero filter, horizontal range < 60 m,
centroid and scale 60 normalisation, 0.01 quantisation: all settings), voxelised with the constant
feature 1, embedded in batches under torch.inference_mode, in eval mode.

Training lands in a later release: until then a learned method refuses to embed without weights.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vinebench.errors import VinebenchError
from vinebench.methods.base import MethodEntry, MethodMeta, Progress
from vinebench.methods.learned import LearnedMethod, UntrainedError, WeightsError

__all__ = ["SparseNetMethod", "UntrainedError", "WeightsError", "build", "ENTRIES"]

PREPROCESSING = {"drop_zero": True, "max_range": 60.0, "normalise": True, "scale": 60.0,
                 "quantization_size": 0.01}
DEFAULTS = {"device": "auto", "batch_size": 8, "threads": None, **PREPROCESSING}


class SparseNetMethod(LearnedMethod):
    """A Minkowski-family network behind the Method interface.

    `config` keys: device ('auto' = CUDA when available, else CPU), batch_size (clouds per forward
    pass), threads (torch CPU threads; None leaves torch's default), and the preprocessing settings
    drop_zero, max_range, normalise, scale, quantization_size.
    """

    def __init__(self, meta: MethodMeta, config: Mapping[str, Any], *, allow_untrained: bool = False):
        from vinebench.methods.minkowski_nets import build_network
        from vinebench.preprocess import Preprocessing

        super().__init__(meta, config, lambda: build_network(meta.name),
                         allow_untrained=allow_untrained)
        self.preprocessing = Preprocessing.from_config(self.config)

    # ---- embedding ---------------------------------------------------------------------------
    def voxelise(self, cloud: np.ndarray) -> np.ndarray:
        return self.preprocessing(cloud)

    def network_input(self, cloud: np.ndarray) -> np.ndarray:
        """The network input of one scan: its voxel coordinates."""
        return self.voxelise(cloud)

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        self.require_weights()
        return self._embed_voxels([self.voxelise(c) for c in clouds], progress)

    def _embed_voxels(self, voxels: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        import torch

        from vinebench.nn import SparseTensor

        out = np.zeros((len(voxels), self.meta.dim), dtype=np.float32)
        with torch.inference_mode():
            for start in range(0, len(voxels), self.batch_size):
                chunk = voxels[start:start + self.batch_size]
                keep = [i for i, v in enumerate(chunk) if len(v)]  # an empty cloud stays all zeros
                if keep:
                    x = SparseTensor.from_voxels([chunk[i] for i in keep], device=self.device)
                    y = self.net(x).float().cpu().numpy()
                    out[[start + i for i in keep]] = y
                if progress is not None:
                    progress(len(chunk))
        return out


def build(spec: str, config: Mapping[str, Any] | None = None, *, allow_untrained: bool = False,
          **overrides: Any) -> SparseNetMethod:
    """The method named by 'name' or 'name+variant', with `config` and `overrides` applied.

    allow_untrained=True lets embed() run on the initial (seeded random) weights: benchmarks use it
    to time networks without checkpoints. `vinebench run` never passes it.
    """
    name, _, variant = spec.partition("+")
    if name not in ENTRIES:
        raise VinebenchError(f"{name!r} is not one of the Minkowski-family methods "
                             f"({', '.join(sorted(ENTRIES))})")
    entry = ENTRIES[name]
    full = entry.config_for(variant or None, **{**dict(config or {}), **overrides})
    return SparseNetMethod(entry.meta, full, allow_untrained=allow_untrained)


_VARIANTS = {
    "raw": {"normalise": False},  # ablation: metres, no centroid / scale normalisation
}

MINKUNEXT_META = MethodMeta(
    name="minkunext", family="minkowski", learned=True, dim=512, similarity="euclidean",
    input_kind="voxels", params=43_477_473,
    citation="Cabrera et al., MinkUNeXt: Point Cloud-based Large-scale Place Recognition using 3D "
             "Sparse Convolutions, 2025",
    description="Sparse U-Net of MinkNeXt blocks, 1x1x1 conv to 512, GeM at tensor stride 2",
)
MINKUNEXT_VINE_META = MethodMeta(
    name="minkunext_vine", family="minkowski", learned=True, dim=192, similarity="euclidean",
    input_kind="voxels", nested_dims=(64, 128, 192), params=27_855_841,
    citation="MinkUNeXt-VINE (the seed paper): pruned MinkUNeXt with Matryoshka training",
    description="MinkUNeXt pruned after the first decoder block: GeM at tensor stride 4, 192-D "
                "with Matryoshka prefixes 64 and 128",
)
MINKLOC3DV2_META = MethodMeta(
    name="minkloc3dv2", family="minkowski", learned=True, dim=256, similarity="euclidean",
    input_kind="voxels", params=2_663_567,
    citation="Komorowski, Improving Point Cloud Based Place Recognition with Ranking-based Loss "
             "and Large Batch Training, ICPR 2022",
    description="MinkFPN with ECA basic blocks (planes 64-128-64-32), two top-down steps, GeM, 256-D",
)


def _factory(meta: MethodMeta):
    def factory(config: dict[str, Any]) -> SparseNetMethod:
        return SparseNetMethod(meta, config)

    factory.__name__ = f"build_{meta.name}"
    return factory


def _entry(meta: MethodMeta) -> MethodEntry:
    return MethodEntry(meta=meta, factory=_factory(meta), defaults=dict(DEFAULTS),
                       variants=dict(_VARIANTS))


MINKUNEXT = _entry(MINKUNEXT_META)
MINKUNEXT_VINE = _entry(MINKUNEXT_VINE_META)
MINKLOC3DV2 = _entry(MINKLOC3DV2_META)

ENTRIES = {"minkunext": MINKUNEXT, "minkunext_vine": MINKUNEXT_VINE, "minkloc3dv2": MINKLOC3DV2}
