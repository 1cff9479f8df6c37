"""Training for a protocol's cells: one model per distinct training set, from names to models.

A protocol's cells often share their training scans (a zone protocol has one cell; a 5 x 5 months
matrix trains on 5 sets): `distinct_training_sets` groups the cells by the hash of their training
set, and `train_protocol` trains (or finds) one model per group. `trained_method` is what a run of
one cell needs: the method with the weights of the cell's model loaded, training it first when the
model store has none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from vinebench.data.store import DatasetStore
from vinebench.errors import VinebenchError
from vinebench.registry import method_entry, parse_method_spec, protocol as get_protocol
from vinebench.train.distributed import Group
from vinebench.train.modelstore import ModelStore, TrainedModel
from vinebench.train.recipes import TrainingPlan, recipe as get_recipe
from vinebench.train.trainer import settings_summary, train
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
    from vinebench.train.interface import Trainable

    name, variant = parse_method_spec(spec)
    entry = method_entry(name)
    if not entry.meta.learned:
        raise NotLearnedError(f"method {name!r} is {entry.meta.kind}: it has nothing to train "
                              "(run it directly with `vinebench run`)")
    overrides = {"device": device} if device is not None and "device" in entry.defaults else {}
    method = entry.factory(entry.config_for(variant, **overrides))
    if not isinstance(method, Trainable):
        raise NotLearnedError(f"method {name!r} is learned but cannot be trained by vinebench "
                              "(it does not implement vinebench.train.interface.Trainable); load "
                              "its weights with --weights")
    return method


def distinct_training_sets(protocol, store: DatasetStore) -> list[TrainingCells]:
    """One entry per distinct training set of the protocol's cells, in cell order."""
    table = protocol.select(store.table)
    groups: dict[str, tuple[list[str], TrainingSet]] = {}
    for split in protocol.splits(table):
        data = training_set(store, table, split, where=f" of protocol {protocol.name}")
        cells, _ = groups.setdefault(data.hash(), ([], data))
        cells.append(split.label)
    return [TrainingCells(tuple(cells), data) for cells, data in groups.values()]


def plan_for(spec: str, recipe: str, device_type: str, epochs: int | None = None,
             batch_size: int | None = None, seed: int | None = None) -> TrainingPlan:
    return get_recipe(recipe, device_type).plan(spec).with_overrides(epochs, batch_size, seed)


def train_protocol(spec: str, protocol_name: str, store: DatasetStore, *, recipe: str = "auto",
                   epochs: int | None = None, batch_size: int | None = None, seed: int | None = None,
                   device: str | None = None, models: ModelStore | None = None, resume: bool = False,
                   quiet: bool = False, group: Group | None = None,
                   say: Callable[[str], None] = print) -> list[TrainingOutcome]:
    """Train (or find) the model of each distinct training set of the protocol's cells."""
    protocol = get_protocol(protocol_name)
    if store.dataset != protocol.dataset:
        raise VinebenchError(f"protocol {protocol.name!r} is for dataset {protocol.dataset!r}, but "
                             f"{store.root} holds {store.dataset!r}: pick a {store.dataset} protocol")
    method = trainable_method(spec, device)
    plan = plan_for(spec, recipe, method.device.type, epochs, batch_size, seed)
    sets = distinct_training_sets(protocol, store)
    say(f"{spec} on {protocol.name}: {len(sets)} training set{'s' if len(sets) > 1 else ''}; "
        f"{settings_summary(plan)}")
    outcomes = []
    for i, group_cells in enumerate(sets, 1):
        d = group_cells.data.describe()
        say(f"[{i}/{len(sets)}] cells {', '.join(group_cells.cells)}: {d['scans']} training scans, "
            f"{d['positives_per_scan']:.1f} positives a scan")
        model = train(method, store, group_cells.data, plan, models=models, resume=resume,
                      quiet=quiet, group=group, say=say)
        outcomes.append(TrainingOutcome(group_cells.cells, model))
    return outcomes


def trained_method(spec: str, store: DatasetStore, table: pd.DataFrame, split, plan: TrainingPlan,
                   *, device: str | None = None, models: ModelStore | None = None,
                   quiet: bool = False, say: Callable[[str], None] = print):
    """(method with the cell's trained weights loaded, the model): the model kept for the split's
    training set under `plan`, trained first (resuming an interrupted training) when missing."""
    method = trainable_method(spec, device)
    data = training_set(store, table, split)
    models = models or ModelStore()
    model = train(method, store, data, plan, models=models, resume=True, quiet=quiet, say=say)
    method.load_weights(Path(model.weights))
    return method, model
