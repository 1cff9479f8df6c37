"""How a method trains: the settings a method entry declares for each recipe.

A `MethodEntry` (vinebench.methods.base) names its training as recipe name -> `TrainSettings`
(`training`, and `variant_training` for variants that train otherwise); vinebench.train.recipes
derives the `cpu` and `smoke` settings of a method that declares none from shared schedules.
This module imports no torch: the method entries that use it are imported to list methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from vinebench.errors import VinebenchError

SCHEDULES = ("multistep", "step")
OPTIMIZERS = ("adam",)


class RecipeError(VinebenchError):
    """A recipe that does not exist or has no settings for a method."""


@dataclass(frozen=True)
class Schedule:
    """The learning rate of each epoch (numbered from 0).

    multistep: lr * gamma ** (milestones passed), torch's MultiStepLR stepped once per epoch;
    step: max(lr * gamma ** (epoch // every), floor), PointNetVLAD's staircase decay.
    """

    kind: str = "multistep"
    milestones: tuple[int, ...] = ()
    gamma: float = 0.1
    every: int = 1
    floor: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in SCHEDULES:
            raise RecipeError(f"schedule kind {self.kind!r}: use one of {', '.join(SCHEDULES)}")
        if self.every < 1:
            raise RecipeError(f"schedule step every {self.every} epochs: give a positive number")

    def lr(self, base: float, epoch: int) -> float:
        if self.kind == "multistep":
            return base * self.gamma ** sum(1 for m in self.milestones if m <= epoch)
        return max(base * self.gamma ** (epoch // self.every), self.floor)

    def stretched(self, old_epochs: int, new_epochs: int) -> Schedule:
        """The milestones moved in proportion to a new number of epochs."""
        if self.kind != "multistep" or old_epochs == new_epochs:
            return self
        return replace(self, milestones=tuple(max(1, round(m * new_epochs / old_epochs))
                                              for m in self.milestones))


@dataclass(frozen=True)
class QuadrupletSettings:
    """The tuples of PointNetVLAD's training (vinebench.train.quadruplets): `positives` and
    `negatives` per query; from epoch `mine_from` (counted from 1) on, `hard` of the negatives are
    the closest in descriptor space among up to `sampled` of the query's negatives, with the
    descriptors cached at the start of the epoch for the epoch's queries and for `pool` training
    scans (None: all, as the original code)."""

    positives: int = 2
    negatives: int = 18
    hard: int = 10
    sampled: int = 4000
    mine_from: int = 2
    pool: int | None = None

    @property
    def size(self) -> int:
        """Elements of one tuple: the query, its positives and negatives, the other negative."""
        return 2 + self.positives + self.negatives

    def __post_init__(self) -> None:
        if self.positives < 1 or self.negatives < 1:
            raise RecipeError("a quadruplet needs at least one positive and one negative")
        if not 0 <= self.hard <= self.negatives:
            raise RecipeError(f"hard negatives {self.hard}: give 0 to negatives ({self.negatives})")
        if self.mine_from < 1 or self.sampled < 1 or (self.pool is not None and self.pool < 1):
            raise RecipeError("mine_from, sampled and pool must be positive")


@dataclass(frozen=True)
class LossOptions:
    """The loss settings a recipe holds (the seed's: MinkLoc3Dv2 / MinkUNeXt configs)."""

    k: int = 4                      # positives_per_query
    tau: float = 0.01               # tau1, the sigmoid temperature
    pos_margin: float = 0.0         # contrastive
    neg_margin: float = 1.0
    matryoshka_weights: tuple[float, ...] = (1.0, 0.5, 0.25)
    # Weights of the multi-loss variants' second and third terms: the seed's clustering_importance.
    second_weight: float = 0.5
    third_weight: float = 0.5


@dataclass(frozen=True)
class TrainSettings:
    """How one method trains: optimiser, schedule, batches, loss options.

    `batch_size` elements per batch (pairs from the sampler, or whole tuples with `quadruplets`),
    embedded `chunk` at a time by multistage backprop; `max_batches` caps the batches of an epoch
    (None: the whole epoch).
    """

    epochs: int
    batch_size: int
    chunk: int
    lr: float
    weight_decay: float
    schedule: Schedule
    optimizer: str = "adam"
    max_batches: int | None = None
    augment: bool = True
    loss: LossOptions = field(default_factory=LossOptions)
    quadruplets: QuadrupletSettings | None = None
    validation: int | None = None  # training scans held out for the curve (vinebench.train.validation)

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise RecipeError(f"epochs must be positive, not {self.epochs}")
        if self.batch_size < 4 or self.batch_size % 2:
            raise RecipeError(f"batch size {self.batch_size}: give an even number of at least 4 "
                              "(batches are made of positive pairs)")
        if self.chunk < 1:
            raise RecipeError(f"chunk must be positive, not {self.chunk}")
        if self.optimizer not in OPTIMIZERS:
            raise RecipeError(f"optimizer {self.optimizer!r}: use one of {', '.join(OPTIMIZERS)}")
        if self.validation is not None and self.validation < 2:
            raise RecipeError(f"validation slice of {self.validation} scans: give at least 2, or "
                              "none (no slice held out)")
        q = self.quadruplets
        if q is not None and self.batch_size % q.size:
            raise RecipeError(f"batch size {self.batch_size}: give a multiple of {q.size}, the "
                              f"elements of one tuple (a query, {q.positives} positives, "
                              f"{q.negatives} negatives and another negative)")
