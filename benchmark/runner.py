"""One cell of the benchmark: a method on a protocol on a dataset, into one result record."""

from __future__ import annotations

import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from vinebench import record_lock, results
from vinebench.atomic import check_writable
from vinebench.checkpoints import check_checkpoint_file
from vinebench.data.store import DatasetStore
from vinebench.embedding import embed_splits, query_context, ranker
from vinebench.errors import RecordError, VinebenchError
from vinebench.eval.evaluate import evaluate
from vinebench.methods.base import (SIMILARITIES, Learned, Method, MethodEntry, Trainable,
                                    device_of)
from vinebench.arguments import SEED_MAX
from vinebench.paths import writable_cache_dir
from vinebench.protocols.base import Protocol
from vinebench.provenance import provenance
from vinebench.record import (Inputs, Trained, dataset_doc, make_record, record_inputs, same_inputs,
                              training_doc)
from vinebench.registry import ResolvedMethod, protocol as get_protocol, resolve_method
from vinebench.results import OVERWRITE_MODES
from vinebench.synth.presets import PRESETS, Preset

if TYPE_CHECKING:
    from vinebench.train.recipes import TrainingPlan

Overwrite = Literal["never", "always", "missing"]


class UntrainableError(VinebenchError):
    """A learned method run without --weights that vinebench cannot train."""


@dataclass(frozen=True)
class RunOptions:
    method: str
    protocol: str
    data: Path | None = None
    out: Path = Path("runs")
    seed: int = 0
    overwrite: Overwrite = "missing"
    quiet: bool = False
    cache: bool = True
    weights: Path | None = None
    device: str | None = None
    preset: Preset = PRESETS["default"]
    verify: bool = True  # check every scan read against its checksum (off only to time the check)
    descriptors: Path | None = None  # `precomputed`: the file holding one descriptor per scan
    similarity: str | None = None    # `precomputed`: how those descriptors are compared
    # Training, for a learned method run without --weights (see vinebench.train):
    recipe: str = "auto"
    epochs: int | None = None
    batch_size: int | None = None
    train_seed: int | None = None    # None: the recipe's seed
    validation: int | None = None    # training scans held out for the training curve
    continued: bool = False          # --epochs continues the recipe's schedule (a budget study)
    models: Path | None = None       # the model store (default: <cache folder>/models)
    train_missing: bool = True       # False (--models DIR): a model must be in `models` already
    say: Callable[[str], None] = print  # where the run says that it trains, and which model it uses


@dataclass(frozen=True)
class RunOutcome:
    path: Path
    record: dict
    reused: bool


def open_data(data: Path | None, dataset: str, preset: Preset = PRESETS["default"],
              verify: bool = True, sensor: str | None = None) -> DatasetStore:
    """The store at `data`, or else the synthetic twin of `dataset` at `preset` (built once into
    the cache folder, with the scans of `sensor` alone when one is named; see vinebench.synth).
    With `sensor` the store is seen as holding that sensor's scans only
    (DatasetStore.for_sensors): what a protocol of one sensor reads, and keys its records by."""
    sensors = None if sensor is None else (sensor,)
    if data is not None:
        store = DatasetStore.open(data, verify=verify)
        return store if sensors is None else store.for_sensors(sensors)
    from vinebench.synth import default_store

    return default_store(dataset, preset, sensors=sensors, verify=verify)


def run(opts: RunOptions) -> RunOutcome:
    """Resolve the names, build the method, open the data, split it, embed the scans, evaluate,
    record, save. Everything that can be checked without the data is checked first."""
    started = time.perf_counter()
    cell = resolve(opts)
    path = results.record_path(opts.out, cell.protocol.dataset, cell.protocol.name,
                               opts.method + record_tag(cell, opts))
    with record_lock.writing(path):
        return _run_cell(cell, path, opts, started)


def _run_cell(cell: Cell, path: Path, opts: RunOptions, started: float) -> RunOutcome:
    """The run of a resolved cell, while this process holds the lock of its record."""
    existing = _existing(path, opts.overwrite)
    method = build(cell, opts)
    plan = training_plan(cell, method, opts)
    store = open_data(opts.data, cell.protocol.dataset, opts.preset, opts.verify,
                      cell.protocol.sensor)
    _check_dataset(cell.protocol, store)
    if existing is not None and opts.overwrite == "never":
        _check_kept(path, existing, record_inputs(cell.method, cell.protocol, method, store), plan)
        return RunOutcome(path, existing, reused=True)
    if existing is not None:
        # The protocol and the data are known before any training: a record of others is refused
        # before a model is trained for it.
        _refuse_other_inputs(path, same_inputs(
            existing, existing["method"], {"hash": cell.protocol.hash()}, dataset_doc(store)))
    table = cell.protocol.select(store.table)
    splits = cell.protocol.splits(table)
    t0 = time.perf_counter()
    trained = train_needed(method, plan, store, table, splits, opts, cell.protocol.name)
    train_s = time.perf_counter() - t0
    inputs = record_inputs(cell.method, cell.protocol, method, store, trained)
    if existing is not None:
        _check_reusable(path, existing, inputs)
        return RunOutcome(path, existing, reused=True)
    t0 = time.perf_counter()
    embedded = embed_splits(method, store, table, splits, trained, inputs, opts.cache, opts.quiet)
    embed_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    evaluation = evaluate(table, splits, embedded.per_split, ranker(method), method.meta.dim,
                          method.meta.nested_dims, opts.quiet, query_context(store, table),
                          method.meta.similarity)
    timings = {"embed_s": embed_s, "eval_s": time.perf_counter() - t0,
               "total_s": time.perf_counter() - started, **embedded.counts()}
    if trained is not None:
        timings["train_s"] = train_s
    record = make_record(inputs, evaluation, embedded.dropped, timings,
                         provenance(device_of(method), opts.seed), training_doc(trained, splits))
    record.save(path)
    return RunOutcome(path, record.to_json(), reused=False)


@dataclass(frozen=True)
class Cell:
    """What a run's names resolve to."""

    method: ResolvedMethod
    protocol: Protocol


def resolve(opts: RunOptions) -> Cell:
    """The method entry, its full config and the protocol a run names (unknown names refused)."""
    if opts.overwrite not in OVERWRITE_MODES:
        raise VinebenchError(f"--overwrite {opts.overwrite!r}: use one of {', '.join(OVERWRITE_MODES)}")
    for value in (opts.seed, opts.train_seed):
        if value is not None and not 0 <= value <= SEED_MAX:
            raise VinebenchError(f"--seed {value}: give a seed from 0 to {SEED_MAX}")
    method = resolve_method(opts.method)
    protocol = get_protocol(opts.protocol)
    entry = method.entry
    method = method.with_config(**_device_override(entry, opts.device),
                                **_descriptor_override(entry, opts))
    if opts.weights is not None:
        if not entry.meta.learned:
            raise VinebenchError(f"method {method.name!r} is {entry.meta.kind} and takes no --weights")
        check_checkpoint_file(opts.weights)
    _check_training_options(entry, opts)
    check_models_folder(opts)
    check_writable(opts.out, "--out")
    if opts.cache:
        writable_cache_dir()
    return Cell(method, protocol)


def record_tag(cell: Cell, opts: RunOptions) -> str:
    """What a record's file name adds to the method spec so that the records of one cell trained
    otherwise sit side by side: `-seed<S>` for a training seed other than the recipe's, and
    `-epochs<N>` for a training continued to N epochs. Empty for the recipe's own training."""
    if not cell.method.learned or opts.weights is not None:
        return ""
    return tag_of(opts.train_seed, opts.recipe, opts.device,
                  opts.epochs if opts.continued else None)


def tag_of(train_seed: int | None, recipe_name: str, device: str | None,
           continued_epochs: int | None) -> str:
    """The `record_tag` of a learned method's training (recipe 'auto' resolved on `device`)."""
    from vinebench.nn.runtime import resolve_device
    from vinebench.train.recipes import recipe

    tag = ""
    if train_seed is not None and train_seed != recipe(recipe_name, resolve_device(device).type).seed:
        tag += f"-seed{train_seed}"
    if continued_epochs is not None:
        tag += f"-epochs{continued_epochs}"
    return tag


def _check_dataset(protocol: Protocol, store: DatasetStore) -> None:
    if store.dataset != protocol.dataset:
        raise VinebenchError(f"protocol {protocol.name!r} is for dataset {protocol.dataset!r}, but "
                             f"{store.root} holds {store.dataset!r}: pick a {store.dataset} protocol")


def _check_training_options(entry: MethodEntry, opts: RunOptions) -> None:
    given = [flag for flag, value in (("--recipe", None if opts.recipe == "auto" else opts.recipe),
                                      ("--epochs", opts.epochs), ("--batch-size", opts.batch_size),
                                      ("--validation", opts.validation),
                                      ("--models", None if opts.train_missing else opts.models))
             if value is not None]
    if given and not entry.meta.learned:
        raise VinebenchError(f"{given[0]} is for learned methods; method {entry.meta.name!r} is "
                             f"{entry.meta.kind} and trains nothing: leave {given[0]} out")
    if given and opts.weights is not None:
        does = "finds a trained model" if given[0] == "--models" else "trains a model"
        raise VinebenchError(f"{given[0]} {does}, but --weights gives one: leave out "
                             f"{given[0]} or --weights")
    check_training_values(opts.recipe, opts.epochs, opts.batch_size)
    if any(flag != "--models" for flag in given):  # the plan they make, before any data is read
        from vinebench.nn.runtime import resolve_device
        from vinebench.train.cells import plan_for

        plan_for(opts.method, opts.recipe, resolve_device(opts.device).type, opts.epochs,
                 opts.batch_size, opts.train_seed, opts.validation, opts.continued)


def check_training_values(recipe: str = "auto", epochs: int | None = None,
                          batch_size: int | None = None) -> None:
    """A known recipe name and positive counts: what every command that trains checks first."""
    from vinebench.train.recipes import recipe as get_recipe

    get_recipe(recipe)
    for flag, value in (("--epochs", epochs), ("--batch-size", batch_size)):
        if value is not None and value < 1:
            raise VinebenchError(f"{flag} {value}: give a positive number")


def build(cell: Cell, opts: RunOptions) -> Method:
    """The seeded method, with its weights loaded when the run gives them."""
    _seed_everything(opts.seed)
    method = cell.method.build()
    if isinstance(method, Learned):
        if opts.weights is not None:
            method.load_weights(Path(opts.weights))
        elif not isinstance(method, Trainable) and method.weights_hash is None:
            raise UntrainableError(f"method {cell.method.name!r} has no trained weights and vinebench cannot "
                                 "train it: pass --weights PATH with a checkpoint of the network")
    return method


def training_plan(cell: Cell, method: Method, opts: RunOptions) -> TrainingPlan | None:
    """The training a learned method without --weights needs (None when it needs none)."""
    if not isinstance(method, Trainable) or opts.weights is not None or method.weights_hash:
        return None
    from vinebench.train.cells import plan_for

    return plan_for(cell.method.spec, opts.recipe, method.device.type, opts.epochs, opts.batch_size,
                    opts.train_seed, opts.validation, opts.continued)


def train_needed(method: Method, plan: TrainingPlan | None, store: DatasetStore, table, splits,
                 opts: RunOptions, protocol: str | None = None) -> Trained | None:
    """The model of each of the splits' training sets, found in the model store or trained
    (unless opts.train_missing is False: then a missing model is an error)."""
    if plan is None:
        return None
    from vinebench.train.cells import models_for_splits
    from vinebench.train.modelstore import ModelStore

    return Trained(plan, models_for_splits(
        method, store, table, splits, plan, models=ModelStore(opts.models), quiet=opts.quiet,
        say=opts.say, protocol=protocol,
        train_command=None if opts.train_missing else train_command(opts)))


def train_command(opts: RunOptions) -> str:
    """The `vinebench train` that makes the models a run with these options uses."""
    words = ["vinebench", "train", "--method", opts.method, "--protocol", opts.protocol]
    if opts.data is not None:
        words += ["--data", str(opts.data)]
    elif opts.preset.name != PRESETS["default"].name:
        words += ["--preset", opts.preset.name]
    for flag, value in (("--recipe", None if opts.recipe == "auto" else opts.recipe),
                        ("--epochs", opts.epochs), ("--batch-size", opts.batch_size),
                        ("--seed", opts.train_seed), ("--validation", opts.validation),
                        ("--device", opts.device), ("--models", opts.models)):
        if value is not None:
            words += [flag, str(value)]
    if opts.continued:  # a longer budget continues the recipe's model, as `train --resume` does
        words.append("--resume")
    return shlex.join(words)


def check_models_folder(opts: RunOptions) -> None:
    """--models DIR without training: DIR must hold a complete model of the method, checked
    before any data is opened (a twin can take minutes to build)."""
    if opts.train_missing or opts.models is None:
        return
    from vinebench.train.modelstore import MissingModelError, ModelStore

    folder = Path(opts.models)
    if not folder.is_dir():
        raise MissingModelError(f"--models {folder}: no such folder; train a model into it "
                                f"with `{train_command(opts)}`")
    if not ModelStore(folder).kept(opts.method):
        raise MissingModelError(f"--models {folder} holds no complete {opts.method} model; train "
                                f"one with `{train_command(opts)}`")


def _check_reusable(path: Path, existing: dict, inputs: Inputs) -> None:
    _refuse_other_inputs(path, same_inputs(existing, inputs.method, inputs.protocol,
                                           inputs.dataset))


def _refuse_other_inputs(path: Path, diffs: list[str]) -> None:
    if diffs:
        raise RecordError(f"record {path} was made from other inputs ({'; '.join(diffs)}): "
                          "rerun with --overwrite always to replace it, or pick another --out")


def _check_kept(path: Path, existing: dict, inputs: Inputs, plan: TrainingPlan | None) -> None:
    """Refuse to serve the record that --overwrite never keeps as this run's when it was made
    from other inputs. A model still to be trained is compared by its training plan, since its
    weights are not known before it is trained."""
    method = inputs.method
    if plan is not None:
        method = {**method, "weights_hash": existing["method"].get("weights_hash")}
    diffs = same_inputs(existing, method, inputs.protocol, inputs.dataset)
    if plan is not None and (existing.get("training") or {}).get("plan_hash") != plan.hash():
        diffs.append("the training plan differs")
    if diffs:
        raise RecordError(f"record {path} was made from other inputs than this run's "
                          f"({'; '.join(diffs)}); --overwrite never keeps it as it is, so this run "
                          "has no numbers: rerun with --overwrite always to replace it, or pick "
                          "another --out")


def _existing(path: Path, overwrite: str) -> dict | None:
    if overwrite == "always" or not path.exists():
        return None
    if overwrite == "never":
        try:
            return results.load(path)
        except RecordError:
            raise RecordError(f"record {path} exists but is unreadable, and --overwrite never keeps "
                              "it: delete it or rerun with --overwrite always") from None
    return results.load(path)


def _device_override(entry, device: str | None) -> dict:
    if device is None:
        return {}
    if device not in ("auto", "cpu", "cuda"):
        raise VinebenchError(f"--device {device!r}: use auto, cpu or cuda")
    if "device" in entry.defaults:
        return {"device": device}
    if device == "cuda":
        raise VinebenchError(f"method {entry.meta.name!r} runs on the CPU only; leave out --device cuda")
    return {}


def _descriptor_override(entry: MethodEntry, opts: RunOptions) -> dict:
    """--descriptors FILE and --similarity: given exactly when the method reads its descriptors
    from a file (`precomputed`), whose SHA-256 then keys the config."""
    from vinebench.methods.descriptor_files import file_sha256

    name = entry.meta.name
    given = [flag for flag, value in (("--descriptors", opts.descriptors),
                                      ("--similarity", opts.similarity)) if value is not None]
    if "descriptors" not in entry.defaults:
        if given:
            raise VinebenchError(f"{given[0]} is for --method precomputed; method {name!r} computes "
                                 f"its own descriptors: leave {given[0]} out")
        return {}
    if opts.descriptors is None:
        raise VinebenchError(f"method {name!r} needs --descriptors FILE: one descriptor per scan in "
                             "a .npy, .npz or .h5 file (docs/interop.md, 'Descriptors computed "
                             "elsewhere')")
    if opts.similarity not in SIMILARITIES:
        given_as = "" if opts.similarity is None else f", not {opts.similarity!r}"
        raise VinebenchError(f"method {name!r} needs --similarity {' or '.join(SIMILARITIES)}"
                             f"{given_as}: how its descriptors are compared")
    path = Path(opts.descriptors).absolute()
    return {"descriptors": str(path), "similarity": opts.similarity, "sha256": file_sha256(path)}


def _seed_everything(seed: int) -> None:
    np.random.seed(seed % (2**32))
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)
