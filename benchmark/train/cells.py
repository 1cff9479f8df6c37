"""Training for a protocol's cells: one model per distinct training set, from names to models.

A protocol's cells often share their training scans (a zone protocol has one cell; a 5 x 5 months
matrix trains on 5 sets): `distinct_training_sets` groups the cells by the hash of their training
set, and `train_protocol` trains (or finds) one model per group. `models_for_splits` is what a run
without --weights needs: the model of each group of its splits, trained first when the model store
has none.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import pandas as pd

from vinebench.atomic import check_writable
from vinebench.data.store import DatasetStore
from vinebench.errors import VinebenchError
from vinebench.protocols.base import Split
from vinebench.registry import protocol as get_protocol, resolve_method
from vinebench.train.distributed import Group
from vinebench.train.modelstore import (KeptModel, MissingModelError, ModelKey, ModelStore,
                                        TrainedModel)
from vinebench.train.recipes import TrainingPlan, recipe as get_recipe
from vinebench.train.trainer import model_key, settings_summary, train
from vinebench.train.tuples import TrainingSet, training_set


class NotLearnedError(VinebenchError):
    """A method with nothing to train."""


@dataclass(frozen=True)
class TrainingCells:
    """The cells (split labels) of a protocol that train on one training set."""

    cells: tuple[str, ...]
    data: TrainingSet


@dataclass(frozen=True)
class TrainingOutcome:
    cells: tuple[str, ...]
    model: TrainedModel


def trainable_method(spec: str, device: str | None = None):
    """The method named by spec, built for training on `device`; a method that is not learned is
    a NotLearnedError."""
    from vinebench.methods.base import Trainable

    resolved = resolve_method(spec)
    if not resolved.learned:
        raise NotLearnedError(f"method {resolved.name!r} is {resolved.meta.kind}: it has nothing to "
                              "train (run it directly with `vinebench run`)")
    if device is not None:
        resolved = resolved.with_config(known_only=True, device=device)
    method = resolved.build()
    if not isinstance(method, Trainable):
        raise NotLearnedError(f"method {resolved.name!r} is learned but cannot be trained by vinebench "
                              "(it does not implement vinebench.methods.base.Trainable); load "
                              "its weights with --weights")
    return method


def group_splits(store: DatasetStore, table: pd.DataFrame, splits: Sequence[Split],
                 where: str = "") -> list[tuple[list[int], TrainingSet]]:
    """The splits grouped by their training set: (indices into `splits`, the set), in split order."""
    groups: dict[str, tuple[list[int], TrainingSet]] = {}
    for i, split in enumerate(splits):
        data = training_set(store, table, split, where=where)
        members, _ = groups.setdefault(data.hash(), ([], data))
        members.append(i)
    return list(groups.values())


def distinct_training_sets(protocol, store: DatasetStore) -> list[TrainingCells]:
    """One entry per distinct training set of the protocol's cells, in cell order."""
    table = protocol.select(store.table)
    splits = protocol.splits(table)
    return [TrainingCells(tuple(splits[i].label for i in members), data)
            for members, data in group_splits(store, table, splits, f" of protocol {protocol.name}")]


def plan_for(spec: str, recipe: str, device_type: str, epochs: int | None = None,
             batch_size: int | None = None, seed: int | None = None,
             validation: int | None = None, continued: bool = False) -> TrainingPlan:
    """The recipe's plan of `spec` with the overrides; `continued`: --epochs runs the recipe's
    schedule on (a continuation of the recipe's model) instead of stretching it."""
    base = get_recipe(recipe, device_type).plan(spec)
    if continued and epochs is not None:
        return base.with_overrides(None, batch_size, seed, validation).continued(epochs)
    return base.with_overrides(epochs, batch_size, seed, validation)


def resume_plan(method, data: TrainingSet, stretched: TrainingPlan, continued: TrainingPlan | None,
                models: ModelStore) -> TrainingPlan:
    """What `train --resume --epochs N` trains: the N-epoch plan when a model or checkpoint of it
    is kept (the interrupted training goes on, as before continuations existed); else the
    continuation of the recipe's schedule when a model it continues, or a model or checkpoint of
    it, is kept; else the N-epoch plan afresh."""
    def kept(plan: TrainingPlan) -> bool:
        key = model_key(method, data, plan)
        return models.checkpoint(key).exists() or models.lookup(key) is not None

    if continued is None or kept(stretched):
        return stretched
    key = model_key(method, data, continued)
    if kept(continued) or any(continued.continues(m.record.get("plan"))
                              for m in models.siblings(key)):
        return continued
    return stretched


def train_protocol(spec: str, protocol_name: str,
                   store: DatasetStore | Callable[[], DatasetStore], *, recipe: str = "auto",
                   epochs: int | None = None, batch_size: int | None = None, seed: int | None = None,
                   validation: int | None = None, device: str | None = None,
                   models: ModelStore | None = None, resume: bool = False,
                   quiet: bool = False, group: Group | None = None,
                   say: Callable[[str], None] = print) -> list[TrainingOutcome]:
    """Train (or find) the model of each distinct training set of the protocol's cells. `store`
    may be a function that opens the store: it is called once the names, the recipe and the
    model store folder are checked, since opening a synthetic twin can mean minutes building it.
    With `resume` and more `epochs` than the recipe's, a kept model of the recipe's plan is
    continued (see `resume_plan`)."""
    protocol = get_protocol(protocol_name)
    method = trainable_method(spec, device)
    plan = plan_for(spec, recipe, method.device.type, epochs, batch_size, seed, validation)
    recipe_epochs = plan_for(spec, recipe, method.device.type).settings.epochs
    continued = (plan_for(spec, recipe, method.device.type, epochs, batch_size, seed, validation,
                          continued=True)
                 if resume and epochs is not None and epochs > recipe_epochs else None)
    models = models or ModelStore()
    check_writable(models.root, "--models")
    if callable(store):
        store = store()
    if store.dataset != protocol.dataset:
        raise VinebenchError(f"protocol {protocol.name!r} is for dataset {protocol.dataset!r}, but "
                             f"{store.root} holds {store.dataset!r}: pick a {store.dataset} protocol")
    sets = distinct_training_sets(protocol, store)
    say(f"{spec} on {protocol.name}: {len(sets)} training set{'s' if len(sets) > 1 else ''}; "
        f"{settings_summary(plan)}")
    outcomes = []
    for i, group_cells in enumerate(sets, 1):
        d = group_cells.data.describe()
        say(f"[{i}/{len(sets)}] cells {', '.join(group_cells.cells)}: {d['scans']} training scans, "
            f"{d['positives_per_scan']:.1f} positives a scan")
        chosen = resume_plan(method, group_cells.data, plan, continued, models)
        if chosen is not plan:
            say(f"continuing the recipe's schedule to {epochs} epochs: {settings_summary(chosen)}")
        model = train(method, store, group_cells.data, chosen, models=models, resume=resume,
                      quiet=quiet, group=group, say=say,
                      trained_for={"protocol": protocol.name, "cells": list(group_cells.cells)})
        outcomes.append(TrainingOutcome(group_cells.cells, model))
    return outcomes


@dataclass(frozen=True)
class SplitModel:
    """The model that the splits at `splits` (indices into a protocol's splits) are run with."""

    splits: tuple[int, ...]
    model: TrainedModel


def models_for_splits(method, store: DatasetStore, table: pd.DataFrame, splits: Sequence[Split],
                      plan: TrainingPlan, *, models: ModelStore | None = None, quiet: bool = False,
                      say: Callable[[str], None] = print, protocol: str | None = None,
                      train_command: str | None = None) -> list[SplitModel]:
    """What a run of a protocol without --weights uses: for each distinct training set of its
    splits, the model kept for it under `plan`, trained first (resuming an interrupted training)
    when the model store has none. With `train_command` (the `vinebench train` that makes the
    model) a missing model is not trained but a MissingModelError that says what the store holds
    and quotes the command. `method` is left with the last model's weights."""
    models = models or ModelStore()
    out = []
    for members, data in group_splits(store, table, splits):
        key = model_key(method, data, plan)
        cells = ", ".join(splits[i].label for i in members)
        model = models.lookup(key)  # reads and hashes model.pth: once
        if model is None and train_command is not None:
            raise MissingModelError(missing_model(models, key, store.fingerprint, cells, protocol,
                                                  train_command))
        if model is None:
            d = data.describe()
            say(f"no trained {plan.method} for {cells} yet: training it ({d['scans']} training "
                f"scans; {settings_summary(plan)})")
            model = train(method, store, data, plan, models=models, resume=True, quiet=quiet,
                          say=say, trained_for={"protocol": protocol, "cells": [
                              splits[i].label for i in members]} if protocol else None)
        say(f"{plan.method} for {cells}: {'the kept' if model.reused else 'the new'} model "
            f"{model.weights} (sha256 {model.sha256[:16]})")
        out.append(SplitModel(tuple(members), model))
    return out


def missing_model(models: ModelStore, key: ModelKey, fingerprint: str, cells: str,
                  protocol: str | None, train_command: str) -> str:
    """Why no model of `models` serves `key`: each model of the same method with how it differs,
    and the command that trains the one wanted."""
    of = f" of {protocol}" if protocol and protocol != cells else ""
    wanted = (f"{key.method} (recipe {key.recipe}, seed {key.seed}) trained on dataset fingerprint "
              f"{fingerprint[:12]} for {cells}{of}")
    kept = models.kept(key.method)
    if kept:
        held = "; ".join(f"{m.name}: {_differences(m, key, fingerprint)}" for m in kept)
        there = f"{models.root} holds {len(kept)} other {key.method} model(s) ({held})"
    else:
        there = f"{models.root} holds no complete {key.method} model"
    return f"no model {wanted}: {there}; train it with `{train_command}`"


def _differences(model: KeptModel, key: ModelKey, fingerprint: str) -> str:
    """How a kept model's key differs from `key`, in the words a user chooses them by."""
    theirs = (model.record or {}).get("key") or {}
    row = model.summary()
    said = []
    if theirs.get("recipe") != key.recipe:
        said.append(f"recipe {theirs.get('recipe')}")
    if theirs.get("seed") != key.seed:
        said.append(f"seed {theirs.get('seed')}")
    if row["fingerprint"] != fingerprint:
        said.append(f"dataset {row['dataset']} fingerprint {str(row['fingerprint'])[:12]}")
    elif theirs.get("split_hash") != key.split_hash:
        said.append("other training scans" + (f" (protocol {row['protocol']}, cells "
                                              f"{', '.join(row['cells'] or [])})"
                                              if row["protocol"] else ""))
    if not said and theirs.get("plan_hash") != key.plan_hash:
        said.append("other training settings (epochs, batch size or recipe values)")
    if not said and theirs.get("config_hash") != key.config_hash:
        said.append("another network configuration")
    return ", ".join(said) or "another training"
