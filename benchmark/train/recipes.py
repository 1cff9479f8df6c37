"""Training recipes: named sets of training settings, per method.

A `Recipe` maps method specs to `TrainSettings`; `Recipe.plan(spec)` resolves the settings of one
method (an entry for 'name+variant', else for 'name', else the recipe's default) into a
`TrainingPlan`, the frozen, JSON-able description of one training that result records keep and
that keys the trained model.

- `paper`: the published settings. MinkUNeXt-VINE (and its variants): the seed's, batch 2048 in
  chunks of 4, 200 epochs, Adam lr 1e-3, weight decay 1e-4, MultiStepLR [75, 150] x 0.1, seed 42.
  MinkUNeXt: its own code's (400 epochs, milestones [250, 350], chunks of 4), except its ablation
  variants (design*, dim*), which the seed trained with its 200-epoch schedule. MinkLoc3Dv2: its
  baseline config (batch 2048 in chunks of 128, 400 epochs, milestones [250, 350]).
- `cpu`: a reduced budget for a 2-core machine (see `CPU` below for how it was measured).
- `smoke`: a few small batches, for tests and CI.
- `auto`: `paper` on a CUDA device, `cpu` otherwise.

No recipe holds out a validation slice (`TrainSettings.validation`): holding scans out changes what
a model learns, so the models kept before the slice existed keep their keys only while it is off.
`--validation N` holds out N training scans for the training curve; the plan then says so, and
keys another model.

PointNetVLAD and LPD-Net train on quadruplet tuples (`TrainSettings.quadruplets`, see
vinebench.train.quadruplets) with their own settings in every recipe. `paper` is their code:
PointNetVLAD's batches of 2 tuples of a query, 2 positives, 18 negatives and another negative, 20
epochs, Adam 5e-5 x 0.9 every 5 epochs down to 1e-5, no weight decay, hard negatives mined from
cached embeddings; LPD-Net's code (train_lpdnet.py) trains the same way on batches of one tuple
with 14 negatives. `cpu` and `smoke` give both networks PointNetVLAD's tuples.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

from vinebench.errors import UnknownNameError, VinebenchError
from vinebench.hashing import config_hash
from vinebench.train.losses import LossOptions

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


@dataclass(frozen=True)
class TrainingPlan:
    """One method's training under a recipe: what a record keeps and what keys the model."""

    recipe: str
    method: str
    seed: int
    settings: TrainSettings

    def to_json(self) -> dict:
        plan = json.loads(json.dumps(asdict(self), allow_nan=False))
        # Settings that are off leave the plan as it was before they existed, so its hash (and the
        # model it keys) stays the same: pair training, no validation slice.
        for name in ("quadruplets", "validation"):
            if plan["settings"][name] is None:
                del plan["settings"][name]
        return plan

    def hash(self) -> str:
        return config_hash(self.to_json())

    def lr(self, epoch: int) -> float:
        return self.settings.schedule.lr(self.settings.lr, epoch)

    def with_overrides(self, epochs: int | None = None, batch_size: int | None = None,
                       seed: int | None = None, validation: int | None = None) -> TrainingPlan:
        """The plan with --epochs (milestones stretched to match), --batch-size, --seed and
        --validation (0: no slice held out)."""
        s = self.settings
        if epochs is not None and epochs != s.epochs:
            s = replace(s, epochs=epochs, schedule=s.schedule.stretched(s.epochs, epochs))
        if batch_size is not None:
            s = replace(s, batch_size=batch_size)
        if validation is not None:
            s = replace(s, validation=validation or None)
        return replace(self, settings=s, seed=self.seed if seed is None else seed)

    def continued(self, epochs: int) -> TrainingPlan:
        """The plan run on to `epochs` with its schedule unchanged: its first epochs are this
        plan's, so a model of this plan continues into one of the longer plan."""
        if epochs <= self.settings.epochs:
            raise RecipeError(f"continuing a {self.settings.epochs}-epoch training to {epochs} "
                              f"epochs: give more than {self.settings.epochs}")
        return replace(self, settings=replace(self.settings, epochs=epochs))

    def continues(self, other: dict) -> bool:
        """Whether the plan `other` (as `to_json` gives it) is this plan stopped after fewer
        epochs, the same in all else."""
        mine, theirs = self.to_json(), json.loads(json.dumps(other, allow_nan=False))
        try:
            shorter = theirs["settings"].pop("epochs") < mine["settings"].pop("epochs")
        except (KeyError, TypeError):
            return False
        return shorter and mine == theirs


@dataclass(frozen=True)
class Recipe:
    name: str
    description: str
    seed: int
    methods: tuple[tuple[str, TrainSettings], ...] = ()
    default: TrainSettings | None = None

    def settings_for(self, spec: str) -> TrainSettings:
        table = dict(self.methods)
        name = spec.partition("+")[0]
        for key in (spec, name):
            if key in table:
                return table[key]
        if self.default is None:
            raise RecipeError(f"recipe {self.name!r} has no settings for method {name!r} (it has "
                              f"{', '.join(sorted({k.partition('+')[0] for k in table}))}): use "
                              "--recipe cpu or smoke")
        return self.default

    def plan(self, spec: str) -> TrainingPlan:
        return TrainingPlan(self.name, spec, self.seed, self.settings_for(spec))


def _multistep(*milestones: int) -> Schedule:
    return Schedule("multistep", tuple(milestones), 0.1)


_ADAM = {"lr": 1e-3, "weight_decay": 1e-4}
_SEED_VINE = TrainSettings(epochs=200, batch_size=2048, chunk=4, schedule=_multistep(75, 150), **_ADAM)
_MINKUNEXT = TrainSettings(epochs=400, batch_size=2048, chunk=4, schedule=_multistep(250, 350), **_ADAM)
_MINKLOC3DV2 = TrainSettings(epochs=400, batch_size=2048, chunk=128, schedule=_multistep(250, 350),
                             **_ADAM)
_ABLATIONS = tuple((f"minkunext+{v}", _SEED_VINE)
                   for v in (*(f"design{i}" for i in range(1, 5)),
                             *(f"dim{d}" for d in (256, 192, 128, 64, 32, 16))))

_QUADRUPLETS = QuadrupletSettings()
_POINTNETVLAD = TrainSettings(epochs=20, batch_size=2 * _QUADRUPLETS.size, chunk=2 * _QUADRUPLETS.size,
                              schedule=Schedule("step", gamma=0.9, every=5, floor=1e-5), lr=5e-5,
                              weight_decay=0.0, augment=False, quadruplets=_QUADRUPLETS)
_LPD_QUADRUPLETS = replace(_QUADRUPLETS, negatives=14)
_LPDNET = replace(_POINTNETVLAD, batch_size=_LPD_QUADRUPLETS.size, chunk=_LPD_QUADRUPLETS.size,
                  quadruplets=_LPD_QUADRUPLETS)


def _point_nets(settings: TrainSettings, lpdnet_chunk: int | None = None
                ) -> tuple[tuple[str, TrainSettings], ...]:
    """PointNetVLAD's and LPD-Net's settings; LPD-Net's graph blocks hold (clouds, 128, points, 20)
    edge features, about 14 GB for a chunk of 22 clouds of 4,096 points on the CPU, hence smaller
    chunks where memory is short."""
    lpd = settings if lpdnet_chunk is None else replace(settings, chunk=lpdnet_chunk)
    return (("pointnetvlad", settings), ("lpdnet", lpd))


PAPER = Recipe("paper",
               "the published settings (seed, MinkUNeXt, MinkLoc3Dv2, PointNetVLAD and LPD-Net code)",
               seed=42, methods=(("minkunext_vine", _SEED_VINE), ("minkunext", _MINKUNEXT),
                                 *_ABLATIONS, ("minkloc3dv2", _MINKLOC3DV2),
                                 ("pointnetvlad", _POINTNETVLAD), ("lpdnet", _LPDNET)))

# Calibrated on the default TEMPO-VINE twin's tempo_livox_zones (4,275 training scans) on the
# 2-core machine: docs/measurements.md gives the measured time and recall.
# The point networks embed 4,096 points per cloud and train on tuples of 22: their budget is
# counted in tuples (3 epochs of at most 4 batches of 4 tuples, 1,056 clouds, hard negatives from
# a pool of 256 cached descriptors), at a higher learning rate than the paper's.
CPU = Recipe("cpu", "a reduced budget for a 2-core CPU: small batches, few epochs", seed=42,
             default=TrainSettings(epochs=3, batch_size=256, chunk=32, max_batches=5,
                                   schedule=_multistep(2), lr=2e-3, weight_decay=1e-4),
             methods=_point_nets(replace(
                 _POINTNETVLAD, epochs=3, batch_size=4 * _QUADRUPLETS.size, chunk=_QUADRUPLETS.size,
                 max_batches=4, lr=5e-4, schedule=_multistep(2),
                 quadruplets=replace(_QUADRUPLETS, pool=256)), lpdnet_chunk=4))
# Eight batches of 32, at a higher learning rate than the paper's to make up for the few steps:
# on the tiny twin MinkUNeXt-VINE's loss on the test zones' scans falls clearly (tests/test_train_smoke).
SMOKE = Recipe("smoke", "tests and CI: a few small batches on the tiny twin", seed=42,
               default=TrainSettings(epochs=2, batch_size=32, chunk=16, max_batches=4,
                                     schedule=_multistep(), lr=3e-3, weight_decay=1e-4),
               methods=_point_nets(replace(
                   _POINTNETVLAD, epochs=2, batch_size=2 * _QUADRUPLETS.size,
                   chunk=_QUADRUPLETS.size, max_batches=3, lr=1e-3, schedule=_multistep(),
                   quadruplets=replace(_QUADRUPLETS, pool=64)), lpdnet_chunk=4))

RECIPES: dict[str, Recipe] = {r.name: r for r in (PAPER, CPU, SMOKE)}
RECIPE_NAMES = ("auto", *RECIPES)


def recipe(name: str, device_type: str = "cpu") -> Recipe:
    """The recipe called `name`; 'auto' is paper on a CUDA device and cpu otherwise."""
    if name == "auto":
        name = "paper" if device_type == "cuda" else "cpu"
    if name not in RECIPES:
        raise UnknownNameError(f"unknown recipe {name!r}: use one of {', '.join(RECIPE_NAMES)}")
    return RECIPES[name]
