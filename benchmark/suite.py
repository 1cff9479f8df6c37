"""Running a suite: every cell through the runner (or one shard's slice of them, see
vinebench.shards), resuming, with missing cells reported; and the state of a suite's cells in a
results folder: done (a record), running (a process holds the record's lock) or missing."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from vinebench.atomic import check_writable
from vinebench.errors import UnknownNameError, VinebenchError, unknown_name
from vinebench.progress import progress_bar
from vinebench.registry import protocol, resolve_method
from vinebench.shards import Cell, Shard, shard_cells
from vinebench.synth.presets import PRESETS, Preset


@dataclass
class CellOutcome:
    method: str
    protocol: str
    status: str  # done, reused, missing, failed
    detail: str = ""
    record: dict | None = None
    path: Path | None = None
    variant: str = ""  # "seed S" or "N epochs" for a suite's other seeds or budgets


def cell_variants(suite, spec: str, training: dict | None) -> list[tuple[str, dict]]:
    """The runs of one cell of `suite`: (label, RunOptions fields) for each training seed and
    budget it declares (one run, with no fields, when it declares none). A suite that declares
    them refuses the options that would contradict them."""
    training = training or {}
    if suite.seeds and training.get("train_seed") is not None:
        raise VinebenchError(f"suite {suite.name} trains with seeds "
                             f"{', '.join(map(str, suite.seeds))}: leave out --seed")
    if suite.budgets and training.get("epochs") is not None:
        raise VinebenchError(f"suite {suite.name} sets the epochs itself (budgets "
                             f"{', '.join(f'{b}x' for b in suite.budgets)}): leave out --epochs")
    runs: list[tuple[str, dict]] = [("", {})]
    if suite.seeds:
        runs = [(f"seed {s}", {"train_seed": s}) for s in suite.seeds]
    if suite.budgets:
        epochs = recipe_epochs(spec, training.get("recipe", "auto"))
        runs = [(" ".join(filter(None, (label, f"{b * epochs} epochs"))),
                 {**fields, **({"epochs": b * epochs, "continued": True} if b > 1 else {})})
                for label, fields in runs for b in suite.budgets]
    return runs


def recipe_epochs(spec: str, recipe: str) -> int:
    """The epochs of `spec` under `recipe` ('auto' resolved on this machine's device)."""
    from vinebench.nn.runtime import resolve_device
    from vinebench.train.cells import plan_for

    return plan_for(spec, recipe, resolve_device(None).type).settings.epochs


def get_suite(name: str):
    from vinebench.protocols.suites import SUITES

    if name not in SUITES:
        raise unknown_name(f"unknown suite {name!r}", name, SUITES,
                           "`vinebench suite list` shows them all")
    return SUITES[name]


def why_missing(spec: str) -> str | None:
    """Why the method of a cell cannot run yet (None when it can)."""
    try:
        resolve_method(spec)
    except UnknownNameError as exc:
        return str(exc).split(" (")[0]
    return None


def is_learned(spec: str) -> bool:
    """Whether the method of a cell can run and is learned."""
    return why_missing(spec) is None and resolve_method(spec).learned


def stores_by_dataset(data: list[Path]) -> dict[str, Path]:
    """Each given store folder under the name of the dataset it holds (one per dataset)."""
    from vinebench.data.store import DatasetStore

    found: dict[str, Path] = {}
    for path in data:
        dataset = DatasetStore.open(path).dataset
        if dataset in found:
            raise VinebenchError(f"--data {found[dataset]} and --data {path} both hold {dataset}: "
                                 "give one store per dataset")
        found[dataset] = Path(path)
    return found


def training_sets_of(stores: dict[str, Path], preset: Preset) -> Callable[[Cell], list[str]]:
    """For a cell, the models it trains, named by method spec and training-set hash (none for a
    method that is not learned or cannot run): what keeps a shard's cells together."""
    from vinebench.runner import open_data
    from vinebench.train.cells import distinct_training_sets

    hashes: dict[str, list[str]] = {}

    def trainings(cell: Cell) -> list[str]:
        spec, proto = cell
        if not is_learned(spec):
            return []
        if proto not in hashes:
            p = protocol(proto)
            store = open_data(stores.get(p.dataset), p.dataset, preset, sensor=p.sensor)
            hashes[proto] = [t.data.hash() for t in distinct_training_sets(p, store)]
        return [f"{spec} {h}" for h in hashes[proto]]

    return trainings


def suite_cells(name: str, data: list[Path], shard: Shard | None = None,
                preset: Preset = PRESETS["default"]) -> list[Cell]:
    """The cells of suite `name`, or of its slice `shard`."""
    cells = get_suite(name).cells()
    if shard is None:
        return cells
    return shard_cells(cells, shard, training_sets_of(stores_by_dataset(data), preset))


def run_suite(name: str, data: list[Path], out: Path, overwrite: str = "missing",
              quiet: bool = False, seed: int = 0, preset: Preset = PRESETS["default"],
              training: dict | None = None, shard: Shard | None = None) -> list[CellOutcome]:
    """Every cell of suite `name` (or of its slice `shard`); `data` holds at most one store per
    dataset (others: default). `training` holds the RunOptions training fields for the learned
    methods' cells, which train their models first when the model store has none (each distinct
    model once)."""
    from vinebench.runner import RunOptions, UntrainableError, run
    from vinebench.train.modelstore import MissingModelError

    suite = get_suite(name)
    check_writable(out, "--out")
    check_suite_training(training or {})
    variants = {spec: cell_variants(suite, spec, training)  # refusals before any cell runs
                for spec in dict.fromkeys(spec for spec, _ in suite.cells())
                if is_learned(spec)}
    stores = stores_by_dataset(data)
    datasets = {proto: protocol(proto).dataset for proto in suite.protocols}
    cells = suite_cells(name, data, shard, preset)
    outcomes = []
    label = f"suite {name}" + (f" shard {shard}" if shard else "")
    with progress_bar(len(cells), label, quiet, unit="cell") as advance:
        for spec, proto in cells:
            reason = why_missing(spec)
            if reason is not None:
                outcomes.append(CellOutcome(spec, proto, "missing", reason))
                advance(1)
                continue
            learned = spec in variants
            for variant, fields in variants.get(spec, [("", {})]):
                try:
                    res = run(RunOptions(method=spec, protocol=proto, data=stores.get(datasets[proto]),
                                         out=out, seed=seed, preset=preset, overwrite=overwrite,
                                         quiet=True, **({**(training or {}), **fields} if learned else {})))
                    outcomes.append(CellOutcome(spec, proto, "reused" if res.reused else "done",
                                                record=res.record, path=res.path, variant=variant))
                except UntrainableError as exc:
                    outcomes.append(CellOutcome(spec, proto, "missing", str(exc).split(":")[0],
                                                variant=variant))
                except MissingModelError as exc:
                    outcomes.append(CellOutcome(spec, proto, "missing", str(exc), variant=variant))
                except VinebenchError as exc:
                    outcomes.append(CellOutcome(spec, proto, "failed", str(exc), variant=variant))
            advance(1)
    return outcomes


def check_suite_training(training: dict) -> None:
    """The training options of a suite, checked before its first cell: a cell that trains may
    come after others have run for minutes."""
    from vinebench.runner import check_training_values
    from vinebench.train.modelstore import MissingModelError

    check_training_values(training.get("recipe", "auto"), training.get("epochs"),
                          training.get("batch_size"))
    models = training.get("models")
    if models is not None and not training.get("train_missing", True) and not Path(models).is_dir():
        raise MissingModelError(f"--models {models}: no such folder; `vinebench train --method M "
                                f"--protocol P --models {models}` trains the models a suite's "
                                "learned cells use into it")


@dataclass
class CellState:
    method: str
    protocol: str
    state: str  # done, running, missing
    path: Path
    record: dict | None = None
    detail: str = ""
    variant: str = ""


def suite_status(name: str, out: Path) -> list[CellState]:
    """Each cell of suite `name` in results folder `out`: running while a process holds its
    record's lock, done when its record is there and readable, missing otherwise."""
    from vinebench import record_lock, results
    from vinebench.errors import RecordError

    from vinebench.runner import tag_of

    suite = get_suite(name)
    states = []
    for spec, proto in suite.cells():
        for variant, fields in (cell_variants(suite, spec, None) if is_learned(spec) else [("", {})]):
            tag = tag_of(fields.get("train_seed"), "auto", None,
                         fields.get("epochs") if fields.get("continued") else None)
            path = results.record_path(out, protocol(proto).dataset, proto, spec + tag)
            if record_lock.running(path):
                states.append(CellState(spec, proto, "running", path, variant=variant))
            elif not path.exists():
                states.append(CellState(spec, proto, "missing", path, variant=variant))
            else:
                try:
                    states.append(CellState(spec, proto, "done", path, results.load(path),
                                            variant=variant))
                except RecordError as exc:
                    states.append(CellState(spec, proto, "missing", path, detail=str(exc),
                                            variant=variant))
    return states
