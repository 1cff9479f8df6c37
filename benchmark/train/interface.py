"""What a learned method implements so that the trainer can train it.

The trainer knows nothing of networks or inputs: it asks the method for the torch module to
optimise, for a batch made of clouds (augmented or not), and for its loss. The Minkowski family
(vinebench.methods.minkowski) implements it with sparse voxel batches; a point-based method
(4,096 points, a quadruplet loss) implements the same four calls.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from vinebench.methods.base import MethodMeta
from vinebench.train.losses import LossFunction, LossOptions

CloudAugmentation = Callable[[np.ndarray], np.ndarray]


@runtime_checkable
class Trainable(Protocol):
    """A learned method the trainer can train.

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
    - `training_loss(options)`: its loss, (outputs, positives, negatives) -> scalar, with the
      recipe's loss options.
    """

    meta: MethodMeta
    config: dict[str, Any]

    @property
    def network(self) -> Any: ...

    def initialise(self, seed: int) -> None: ...

    def model_config(self) -> dict[str, Any]: ...

    def training_module(self) -> Any: ...

    def training_batch(self, clouds: Sequence[np.ndarray],
                       augment: Sequence[CloudAugmentation] | None = None) -> Any: ...

    def training_loss(self, options: LossOptions) -> LossFunction: ...

    def load_state_dict(self, state: Mapping[str, Any], source: str = ...) -> None: ...
