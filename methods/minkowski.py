"""`minkunext`, `minkunext_vine`, `minkloc3dv2`: sparse-convolution networks of the Minkowski family.

The networks (vinebench.methods.minkowski_nets) run on vinebench's own sparse engine (vinebench.nn)
and keep the seed repositories' parameter names and MinkowskiEngine's weight shapes, so checkpoints
saved by the seed code load with `--weights PATH`. This module does not import torch: the factory
does, when a network is built.

Each cloud is preprocessed as docs/reference.md section 1 describes (zero filter, horizontal range < 60 m,
centroid and scale 60 normalisation, 0.01 quantisation: all settings), voxelised with the constant
feature 1, embedded in batches under torch.inference_mode, in eval mode.

The network and its training loss follow the config (see `NETWORK_KEYS`), so the paper's ablations
are variants: `minkunext+design1..4` and `minkunext_vine+design5..9` (table_design_choices.csv) and
`minkunext+dim256..16` (table_dimensionality.csv). The methods implement the trainer's interface
(vinebench.methods.base.Trainable); until weights are loaded or trained they refuse to embed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from vinebench.errors import VinebenchError
from vinebench.methods.base import MethodEntry, MethodMeta, Progress
from vinebench.methods.learned import LearnedMethod, UntrainedError, WeightsError
from vinebench.methods.training import Schedule, TrainSettings

if TYPE_CHECKING:
    from vinebench.methods.training import LossOptions

__all__ = ["SparseNetMethod", "UntrainedError", "WeightsError", "build", "ENTRIES"]

PREPROCESSING = {"drop_zero": True, "max_range": 60.0, "normalise": True, "scale": 60.0,
                 "quantization_size": 0.01}
RUNTIME = {"device": "auto", "batch_size": 8, "threads": None}
# What the network is and how it trains:
# - dim: descriptor size;
# - descriptor: the layer the descriptor comes from: "global" (the full MinkUNeXt's final 1x1x1
#   convolution; MinkLoc3Dv2's only one) or "intermediate" (GeM after the second transposed
#   convolution: MinkUNeXt-VINE's pruned network, 192-D);
# - loss: "tsap", "contrastive" (batch hard), "matryoshka" (TSAP of the nested_dims prefixes),
#   "multi_tsap" (TSAP of the descriptor + TSAP of second_descriptor), "multi_tsap3" (those two +
#   contrastive of the descriptor);
# - second_descriptor: the layer of the multi-loss variants' second term, else None;
# - nested_dims: the Matryoshka prefixes (the method's nested descriptors when loss is matryoshka).
NETWORK_KEYS = ("dim", "descriptor", "loss", "second_descriptor", "nested_dims")
LOSSES = ("tsap", "contrastive", "matryoshka", "multi_tsap", "multi_tsap3")
LAYERS = ("global", "intermediate")
INTERMEDIATE_DIM = 192


class SparseNetMethod(LearnedMethod):
    """A Minkowski-family network behind the Method interface.

    `config` keys: device ('auto' = CUDA when available, else CPU), batch_size (clouds per forward
    pass), threads (torch CPU threads; None leaves torch's default), the preprocessing settings
    drop_zero, max_range, normalise, scale, quantization_size, and the network keys NETWORK_KEYS.
    """

    def __init__(self, meta: MethodMeta, config: Mapping[str, Any], *, allow_untrained: bool = False):
        from vinebench.methods.minkowski_nets import build_network, count_parameters
        from vinebench.preprocess import Preprocessing

        _check_network_config(meta.name, config)
        super().__init__(meta, config, lambda: build_network(meta.name, config),
                         allow_untrained=allow_untrained)
        self.preprocessing = Preprocessing.from_config(self.config)
        nested = tuple(self.config["nested_dims"]) if self.config["loss"] == "matryoshka" else ()
        self.meta = replace(meta, dim=int(self.config["dim"]), nested_dims=nested,
                            params=count_parameters(self.net))
        self._name = meta.name

    # ---- embedding ---------------------------------------------------------------------------
    def voxelise(self, cloud: np.ndarray) -> np.ndarray:
        return self.preprocessing(cloud)

    def network_input(self, cloud: np.ndarray) -> np.ndarray:
        """The network input of one scan: its voxel coordinates."""
        return self.voxelise(cloud)

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        self.require_weights()
        return self.embed_inputs([self.voxelise(c) for c in clouds], progress)

    def embed_inputs(self, voxels: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        """Descriptors of the clouds' voxel coordinates (`network_input`)."""
        import torch

        self.require_weights()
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

    # ---- training (vinebench.methods.base.Trainable) ---------------------------------------
    def training_module(self):
        from vinebench.methods.minkowski_nets import DescriptorOutputs

        return DescriptorOutputs(self.net, self._loss_layers())

    def training_batch(self, clouds: Sequence[np.ndarray],
                       augment: Sequence[Callable[[np.ndarray], np.ndarray]] | None = None):
        """A SparseTensor of the clouds on this method's device; each cloud's points pass through
        its augmentation (in normalised units) between normalisation and quantisation."""
        from vinebench.nn import SparseTensor

        pre = self.preprocessing
        voxels = []
        for i, cloud in enumerate(clouds):
            xyz = pre.normalised(pre.filter(cloud))
            if augment is not None:
                xyz = augment[i](xyz)
            voxels.append(pre.quantise(xyz))
        return SparseTensor.from_voxels(voxels, device=self.device)

    def training_loss(self, options: LossOptions, quadruplets=None):
        """The loss of this config, {layer: (n, d) descriptors} -> scalar, with the recipe's loss
        options (vinebench.methods.losses.descriptor_loss)."""
        from vinebench.methods.losses import descriptor_loss

        if quadruplets is not None:
            raise VinebenchError(f"{self._name} trains on the pair sampler's batches, not on "
                                 "quadruplet tuples: use a recipe without quadruplets")

        return descriptor_loss(self.config["loss"], self.config["descriptor"],
                               self.config["second_descriptor"], self.config["nested_dims"], options)

    def _loss_layers(self) -> tuple[str, ...]:
        layers = [self.config["descriptor"]]
        second = self.config["second_descriptor"]
        if self.config["loss"] in ("multi_tsap", "multi_tsap3") and second not in layers:
            layers.append(second)
        return tuple(layers)


def _check_network_config(name: str, config: Mapping[str, Any]) -> None:
    """One-line errors for network settings that do not make a network."""
    where = f"{name}: setting"
    missing = [k for k in NETWORK_KEYS if k not in config]
    if missing:
        raise VinebenchError(f"{name}: the config lacks {missing[0]!r}")
    dim, layer, loss = config["dim"], config["descriptor"], config["loss"]
    second, nested = config["second_descriptor"], config["nested_dims"]
    if not isinstance(dim, int) or dim < 1:
        raise VinebenchError(f"{where} dim must be a positive integer, not {dim!r}")
    if layer not in LAYERS or (name == "minkloc3dv2" and layer != "global"):
        allowed = ("global",) if name == "minkloc3dv2" else LAYERS
        raise VinebenchError(f"{where} descriptor={layer!r}: use {' or '.join(allowed)}")
    if layer == "intermediate" and dim != INTERMEDIATE_DIM:
        raise VinebenchError(f"{where} dim={dim}: the intermediate descriptor has {INTERMEDIATE_DIM} "
                             f"dimensions; set descriptor=global for other sizes")
    if loss not in LOSSES:
        raise VinebenchError(f"{where} loss={loss!r}: use one of {', '.join(LOSSES)}")
    multi = loss in ("multi_tsap", "multi_tsap3")
    if multi and second not in LAYERS:
        raise VinebenchError(f"{where} loss={loss} needs second_descriptor global or intermediate, "
                             f"not {second!r}")
    if not multi and second is not None:
        raise VinebenchError(f"{where} second_descriptor={second!r} needs loss multi_tsap or "
                             f"multi_tsap3")
    if multi and (name == "minkloc3dv2" or layer == "intermediate") and second != layer:
        raise VinebenchError(f"{where} second_descriptor={second!r}: this network has only the "
                             f"{layer} descriptor")
    if loss == "matryoshka":
        ok = (isinstance(nested, (list, tuple)) and len(nested) > 0
              and all(isinstance(d, int) for d in nested)
              and list(nested) == sorted(set(nested)) and 0 < nested[0] and nested[-1] == dim)
        if not ok:
            raise VinebenchError(f"{where} nested_dims={nested!r}: give increasing prefix sizes "
                                 f"ending at dim={dim}")


def build(spec: str, config: Mapping[str, Any] | None = None, *, allow_untrained: bool = False,
          **overrides: Any) -> SparseNetMethod:
    """The method named by 'name' or 'name+variant', with `config` and `overrides` applied.

    allow_untrained=True lets embed() run on the initial (seeded random) weights: benchmarks use it
    to time networks without checkpoints. `vinebench run` never passes it.
    """
    from vinebench.registry import resolve_method

    resolved = resolve_method(spec, **{**dict(config or {}), **overrides})
    if resolved.name not in ENTRIES:
        raise VinebenchError(f"{resolved.name!r} is not one of the Minkowski-family methods "
                             f"({', '.join(sorted(ENTRIES))})")
    return SparseNetMethod(resolved.meta, resolved.config, allow_untrained=allow_untrained)


_RAW = {"raw": {"normalise": False}}  # ablation: metres, no centroid / scale normalisation
# The design-choice ablations (table_design_choices.csv). 1-4 vary MinkUNeXt's preprocessing and
# loss; 5-8 train the full network with a 192-D global descriptor and a multi-term loss, the second
# term on the same global descriptor (5, 7) or on the intermediate one (6); 9 is MinkUNeXt-VINE.
MINKUNEXT_VARIANTS = {
    **_RAW,
    "design1": {"normalise": False, "quantization_size": 0.01},
    "design2": {"normalise": False, "quantization_size": 0.1},
    "design3": {},
    "design4": {"loss": "contrastive"},
    **{f"dim{d}": {"dim": d} for d in (256, 192, 128, 64, 32, 16)},
}
MINKUNEXT_VINE_VARIANTS = {
    **_RAW,
    "design5": {"descriptor": "global", "loss": "multi_tsap", "second_descriptor": "global"},
    "design6": {"descriptor": "global", "loss": "multi_tsap", "second_descriptor": "intermediate"},
    "design7": {"descriptor": "global", "loss": "multi_tsap3", "second_descriptor": "global"},
    "design8": {"descriptor": "global", "loss": "matryoshka"},
    "design9": {},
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


# The published training. MinkUNeXt-VINE (and its variants): the seed's, batch 2048 in chunks of 4,
# 200 epochs, Adam lr 1e-3, weight decay 1e-4, MultiStepLR [75, 150] x 0.1. MinkUNeXt: its own
# code's (400 epochs, milestones [250, 350]), except its ablation variants (design*, dim*), which
# the seed trained with its 200-epoch schedule. MinkLoc3Dv2: its baseline config (batch 2048 in
# chunks of 128, 400 epochs, milestones [250, 350]).
_ADAM = {"lr": 1e-3, "weight_decay": 1e-4}
SEED_TRAINING = TrainSettings(epochs=200, batch_size=2048, chunk=4,
                              schedule=Schedule("multistep", (75, 150), 0.1), **_ADAM)
MINKUNEXT_TRAINING = TrainSettings(epochs=400, batch_size=2048, chunk=4,
                                   schedule=Schedule("multistep", (250, 350), 0.1), **_ADAM)
MINKLOC3DV2_TRAINING = replace(MINKUNEXT_TRAINING, chunk=128)
_ABLATIONS = (*(f"design{i}" for i in range(1, 5)), *(f"dim{d}" for d in (256, 192, 128, 64, 32, 16)))


def _entry(meta: MethodMeta, network: dict[str, Any], variants: dict[str, dict[str, Any]],
           paper: TrainSettings, variant_paper: tuple[str, ...] = ()) -> MethodEntry:
    defaults = {**RUNTIME, **PREPROCESSING, **network}
    return MethodEntry(meta=meta, factory=_factory(meta), defaults=defaults, variants=variants,
                       training={"paper": paper},
                       variant_training={v: {"paper": SEED_TRAINING} for v in variant_paper})


MINKUNEXT = _entry(MINKUNEXT_META, {"dim": 512, "descriptor": "global", "loss": "tsap",
                                    "second_descriptor": None, "nested_dims": None},
                   MINKUNEXT_VARIANTS, MINKUNEXT_TRAINING, _ABLATIONS)
MINKUNEXT_VINE = _entry(MINKUNEXT_VINE_META, {"dim": 192, "descriptor": "intermediate",
                                              "loss": "matryoshka", "second_descriptor": None,
                                              "nested_dims": [64, 128, 192]},
                        MINKUNEXT_VINE_VARIANTS, SEED_TRAINING)
MINKLOC3DV2 = _entry(MINKLOC3DV2_META, {"dim": 256, "descriptor": "global", "loss": "tsap",
                                        "second_descriptor": None, "nested_dims": None}, dict(_RAW),
                     MINKLOC3DV2_TRAINING)

ENTRIES = {"minkunext": MINKUNEXT, "minkunext_vine": MINKUNEXT_VINE, "minkloc3dv2": MINKLOC3DV2}
