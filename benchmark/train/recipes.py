"""Training recipes: the shared schedules, and how a method's settings under a recipe are found.

A method's entry declares its training (vinebench.methods.base.MethodEntry.training: recipe name
-> TrainSettings, the `paper` settings at least for a method trained as published).
`Recipe.plan(spec)` resolves the settings of one method into a `TrainingPlan`, the frozen,
JSON-able description of one training that result records keep and that keys the trained model.

- `paper`: the published settings, as each entry declares them; a method that declares none is
  refused (`--recipe cpu` or `smoke` trains it).
- `cpu`: a reduced budget for a 2-core machine (see `CPU` below for how it was measured).
- `smoke`: a few small batches, for tests and CI.
- `auto`: `paper` on a CUDA device, `cpu` otherwise.

`cpu` and `smoke` hold two shared schedules, one for methods trained on pairs and one for methods
trained on quadruplet tuples (vinebench.train.quadruplets): a method that declares no settings of
its own for them gets the schedule of its kind of batch (tuples when its paper settings train on
quadruplets), or the schedule with the setting changes it declares.

No recipe holds out a validation slice (`TrainSettings.validation`): holding scans out changes what
a model learns, so the models kept before the slice existed keep their keys only while it is off.
`--validation N` holds out N training scans for the training curve; the plan then says so, and
keys another model.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace

from vinebench.errors import UnknownNameError
from vinebench.hashing import config_hash
from vinebench.methods.training import (QuadrupletSettings, RecipeError, Schedule,
                                        TrainSettings)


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
    """A named training budget. A method's settings under it are those its entry declares for the
    recipe (vinebench.methods.base.MethodEntry.training); a recipe with shared schedules (`cpu`,
    `smoke`) gives a method that declares none the schedule of its kind of batch: `tuples` for a
    method whose paper settings train on quadruplets, `pairs` otherwise."""

    name: str
    description: str
    seed: int
    pairs: TrainSettings | None = None
    tuples: TrainSettings | None = None

    def settings_for(self, spec: str) -> TrainSettings:
        from vinebench.registry import resolve_method

        method = resolve_method(spec)
        declared = method.training()
        own = declared.get(self.name)
        if isinstance(own, TrainSettings):
            return own
        if self.pairs is None or self.tuples is None:
            raise RecipeError(f"recipe {self.name!r} has no settings for method {method.name!r} "
                              f"(its entry declares {', '.join(sorted(declared)) or 'none'}): use "
                              f"--recipe cpu or smoke, or declare training={{{self.name!r}: "
                              "TrainSettings(...)}} in its MethodEntry")
        paper = declared.get("paper")
        tuples = isinstance(paper, TrainSettings) and paper.quadruplets is not None
        shared = self.tuples if tuples else self.pairs
        try:
            return replace(shared, **own) if own else shared
        except TypeError:
            unknown = sorted(set(own) - set(asdict(shared)))
            raise RecipeError(f"method {method.name!r} changes {unknown} of recipe {self.name!r}: "
                              f"TrainSettings has no such setting") from None

    def plan(self, spec: str) -> TrainingPlan:
        return TrainingPlan(self.name, spec, self.seed, self.settings_for(spec))


def _multistep(*milestones: int) -> Schedule:
    return Schedule("multistep", tuple(milestones), 0.1)


PAPER = Recipe("paper", "the published settings, as each method's entry declares them", seed=42)

# Calibrated on the default TEMPO-VINE twin's tempo_livox_zones (4,275 training scans) on the
# 2-core machine: docs/measurements.md gives the measured time and recall.
# The point networks embed 4,096 points per cloud and train on tuples of 22: their budget is
# counted in tuples (3 epochs of at most 4 batches of 4 tuples, 1,056 clouds, hard negatives from
# a pool of 256 cached descriptors), at a higher learning rate than the paper's, with
# PointNetVLAD's tuples (a query, 2 positives, 18 negatives and another negative).
_TUPLES = QuadrupletSettings()
CPU = Recipe("cpu", "a reduced budget for a 2-core CPU: small batches, few epochs", seed=42,
             pairs=TrainSettings(epochs=3, batch_size=256, chunk=32, max_batches=5,
                                 schedule=_multistep(2), lr=2e-3, weight_decay=1e-4),
             tuples=TrainSettings(epochs=3, batch_size=4 * _TUPLES.size, chunk=_TUPLES.size,
                                  max_batches=4, lr=5e-4, weight_decay=0.0, schedule=_multistep(2),
                                  augment=False, quadruplets=replace(_TUPLES, pool=256)))
# Eight batches of 32, at a higher learning rate than the paper's to make up for the few steps:
# on the tiny twin MinkUNeXt-VINE's loss on the test zones' scans falls clearly (tests/test_train_smoke).
SMOKE = Recipe("smoke", "tests and CI: a few small batches on the tiny twin", seed=42,
               pairs=TrainSettings(epochs=2, batch_size=32, chunk=16, max_batches=4,
                                   schedule=_multistep(), lr=3e-3, weight_decay=1e-4),
               tuples=TrainSettings(epochs=2, batch_size=2 * _TUPLES.size, chunk=_TUPLES.size,
                                    max_batches=3, lr=1e-3, weight_decay=0.0, schedule=_multistep(),
                                    augment=False, quadruplets=replace(_TUPLES, pool=64)))

RECIPES: dict[str, Recipe] = {r.name: r for r in (PAPER, CPU, SMOKE)}
RECIPE_NAMES = ("auto", *RECIPES)


def recipe(name: str, device_type: str = "cpu") -> Recipe:
    """The recipe called `name`; 'auto' is paper on a CUDA device and cpu otherwise."""
    if name == "auto":
        name = "paper" if device_type == "cuda" else "cpu"
    if name not in RECIPES:
        raise UnknownNameError(f"unknown recipe {name!r}: use one of {', '.join(RECIPE_NAMES)}")
    return RECIPES[name]
