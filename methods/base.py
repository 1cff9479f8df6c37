"""The interface every place-recognition method implements."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

Similarity = Literal["euclidean", "cosine"]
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

    @property
    def kind(self) -> str:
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


@runtime_checkable
class Reranking(Protocol):
    """A method that ranks a database itself instead of by plain descriptor similarity."""

    def rank(self, database: np.ndarray, queries: np.ndarray, k: int) -> np.ndarray:
        """Indices (len(queries), min(k, len(database))) of database rows, best first."""
        ...


@runtime_checkable
class Learned(Protocol):
    """A method with trainable weights."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass(frozen=True)
class MethodEntry:
    """What a registry name points at: a method's metadata, default config, variants and factory.

    The module that defines an entry must import quickly and without torch, so that listing methods
    stays cheap: import heavy dependencies inside `factory`. `variants` maps a variant name to the
    config keys it changes; `factory(config)` builds the method for one full config.
    """

    meta: MethodMeta
    factory: Callable[[dict[str, Any]], Method]
    defaults: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)

    def config_for(self, variant: str | None = None, **overrides: Any) -> dict[str, Any]:
        from vinebench.errors import UnknownNameError
        from vinebench.registry import closest

        config = dict(self.defaults)
        if variant:
            if variant not in self.variants:
                hint = closest(variant, self.variants)
                raise UnknownNameError(
                    f"method {self.meta.name!r} has no variant {variant!r}"
                    + (f"; did you mean {hint}?" if hint else "")
                    + f" (variants: {', '.join(sorted(self.variants)) or 'none'})")
            config.update(self.variants[variant])
        unknown = sorted(set(overrides) - set(config))
        if unknown:
            raise UnknownNameError(f"method {self.meta.name!r} has no setting {unknown[0]!r}; "
                                   f"settings: {', '.join(sorted(config))}")
        config.update(overrides)
        return config

    def build(self, variant: str | None = None, **overrides: Any) -> Method:
        return self.factory(self.config_for(variant, **overrides))
