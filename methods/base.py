"""The interface every place-recognition method implements."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, get_args, runtime_checkable

import numpy as np

from vinebench.errors import UnknownNameError, unknown_name

Similarity = Literal["euclidean", "cosine"]
SIMILARITIES: tuple[str, ...] = get_args(Similarity)
InputKind = Literal["voxels", "points4096", "raw"]
Progress = Callable[[int], None]


@dataclass(frozen=True)
class MethodMeta:
    """What a method is, as listed by `vinebench list methods` and kept in each result record."""

    name: str
    family: str
    learned: bool
    dim: int
    similarity: Similarity
    input_kind: InputKind = "raw"
    nested_dims: tuple[int, ...] = ()
    params: int | None = None
    citation: str = ""
    description: str = ""
    external: bool = False  # descriptors computed outside vinebench and read from a file

    @property
    def kind(self) -> str:
        if self.external:
            return "external"
        return "learned" if self.learned else "handcrafted"


@runtime_checkable
class Method(Protocol):
    """A place-recognition method.

    `embed` maps point clouds, each an (N, 3+) float32 array in the sensor frame (x, y, z[, intensity]),
    to an (len(clouds), meta.dim) float32 array of global descriptors. The same clouds always give the
    same descriptors. `config` is the method's full configuration as plain JSON-able data; it is kept in
    result records and keys the descriptor cache.
    """

    meta: MethodMeta
    config: dict[str, Any]

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray: ...


def embed_each(describe: Callable[[np.ndarray], np.ndarray], clouds: Sequence[np.ndarray], dim: int,
               progress: Progress | None = None, threads: int = 1) -> np.ndarray:
    """`embed()` of a method that describes one cloud at a time: the (len(clouds), dim) float32
    rows describe(cloud), `progress` advanced by one per cloud. With threads > 1 the clouds are
    described by a thread pool (worth it when `describe` spends its time outside the GIL)."""
    out = np.empty((len(clouds), dim), dtype=np.float32)
    if threads > 1 and len(clouds) > 1:
        with ThreadPoolExecutor(min(threads, len(clouds))) as pool:
            rows = pool.map(describe, clouds)
            for i, row in enumerate(rows):
                out[i] = row
                if progress is not None:
                    progress(1)
        return out
    for i, cloud in enumerate(clouds):
        out[i] = describe(cloud)
        if progress is not None:
            progress(1)
    return out


# ---- optional capabilities: the runner checks them with isinstance ------------------------------
@runtime_checkable
class Staged(Protocol):
    """A method whose embed() is an input step per cloud, then the network (or descriptor) on
    those inputs: embed(clouds) == embed_inputs([network_input(c) for c in clouds]).
    `vinebench bench embed` times the two apart."""

    def network_input(self, cloud: np.ndarray) -> Any: ...

    def embed_inputs(self, inputs: Sequence[Any], progress: Progress | None = None) -> np.ndarray: ...


@runtime_checkable
class Reranking(Protocol):
    """A method that ranks a database itself instead of by plain descriptor similarity."""

    def rank(self, database: np.ndarray, queries: np.ndarray, k: int) -> np.ndarray:
        """Indices (len(queries), min(k, len(database))) of database rows, best first."""
        ...


@runtime_checkable
class Learned(Protocol):
    """A method with trainable weights, run on a device.

    `weights_hash` identifies the loaded weights (None before any are loaded) and goes into every
    record made with them; `device` is where the network runs (a torch.device or its name).
    """

    device: Any
    weights_hash: str | None

    def load_weights(self, path: Path) -> None:
        """Load a checkpoint file; a checkpoint that does not fit is a VinebenchError naming the
        first mismatched parameter."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@runtime_checkable
class Trainable(Protocol):
    """A learned method that vinebench.train can train (for a point-based or a sparse-voxel
    network alike: the trainer knows nothing of networks or inputs).

    - `network`: the module whose `state_dict()` is the trained checkpoint (what `load_weights`
      and `load_state_dict` read back);
    - `initialise(seed)`: fresh initial weights of `network` drawn from `seed`;
    - `model_config()`: the JSON-able settings that decide the trained model (not the device or
      the embedding batch size); it keys the trained-model store;
    - `training_module()`: a module sharing `network`'s parameters whose forward(batch) returns
      {name: (batch size, d) tensor}, the descriptors the loss needs; it must give the same
      outputs for the same batch twice in training mode (no dropout), as multistage backprop
      embeds every chunk twice;
    - `training_batch(clouds, augment)`: the module's input for (N, 3+) float32 clouds in the
      sensor frame, on the method's device; `augment` is None (no augmentation) or one callable
      per cloud, applied to the cloud's points in the method's normalised units;
    - `training_loss(options, quadruplets)`: its loss, (outputs, positives, negatives) -> scalar,
      with the recipe's loss options (a vinebench.methods.training.LossOptions) and, for a method
      trained on quadruplet tuples, the recipe's QuadrupletSettings (None for pair batches); a
      method refuses the kind of batch it does not train on.
    """

    meta: MethodMeta
    config: dict[str, Any]

    @property
    def network(self) -> Any: ...

    def initialise(self, seed: int) -> None: ...

    def model_config(self) -> dict[str, Any]: ...

    def training_module(self) -> Any: ...

    def training_batch(self, clouds: Sequence[np.ndarray],
                       augment: Sequence[Callable[[np.ndarray], np.ndarray]] | None = None) -> Any: ...

    def training_loss(self, options: Any, quadruplets: Any = None) -> Callable[..., Any]: ...

    def load_state_dict(self, state: Mapping[str, Any], source: str = ...) -> None: ...


@runtime_checkable
class DescriptorsByScan(Protocol):
    """A method that holds its descriptors by scan id instead of computing them from clouds
    (`precomputed`): the runner reads no cloud and caches nothing for it.

    `source` says where the descriptors came from; a result record keeps it as
    `method.descriptors`.
    """

    source: dict[str, Any]

    def descriptors_of(self, scan_ids: Sequence[str]) -> np.ndarray:
        """(len(scan_ids), meta.dim) float32, row i the descriptor of scan_ids[i]; exactly these
        scans, or a VinebenchError naming the first scan missing or extra."""
        ...


def device_of(method: Method) -> str:
    """Where a method runs, for records and benchmark rows (handcrafted methods: the CPU)."""
    return str(method.device) if isinstance(method, Learned) else "cpu"


@dataclass(frozen=True)
class MethodEntry:
    """What a registry name points at: a method's metadata, default config, variants and factory.

    The module that defines an entry must import quickly and without torch, so that listing methods
    stays cheap: import heavy dependencies inside `factory`. `variants` maps a variant name to the
    config keys it changes; `factory(config)` builds the method for one full config
    (vinebench.registry.resolve_method is what parses a spec and builds it).

    A learned method declares how it trains: `training` maps a recipe name ('paper', 'cpu',
    'smoke') to its `vinebench.methods.training.TrainSettings`, and `variant_training` maps a
    variant to the recipes it trains otherwise. Without `cpu` or `smoke` settings a method trains
    with those recipes' shared schedules (vinebench.train.recipes); a mapping of setting names to
    values there changes the shared schedule's settings instead of replacing them.
    """

    meta: MethodMeta
    factory: Callable[[dict[str, Any]], Method]
    defaults: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    training: Mapping[str, Any] = field(default_factory=dict)
    variant_training: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def training_for(self, variant: str | None = None) -> dict[str, Any]:
        """Recipe name -> the settings this method (or its variant) declares for it."""
        return {**self.training, **self.variant_training.get(variant or "", {})}

    def config_for(self, variant: str | None = None, **overrides: Any) -> dict[str, Any]:
        config = dict(self.defaults)
        if variant:
            if variant not in self.variants:
                raise unknown_name(f"method {self.meta.name!r} has no variant {variant!r}", variant,
                                   self.variants,
                                   f"variants: {', '.join(sorted(self.variants)) or 'none'}")
            config.update(self.variants[variant])
        unknown = sorted(set(overrides) - set(config))
        if unknown:
            raise UnknownNameError(f"method {self.meta.name!r} has no setting {unknown[0]!r}; "
                                   f"settings: {', '.join(sorted(config))}")
        config.update(overrides)
        return config
