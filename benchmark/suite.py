"""Running a suite: every cell through the runner, resuming, with missing cells reported."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vinebench.atomic import check_writable
from vinebench.errors import UnknownNameError, VinebenchError, unknown_name
from vinebench.progress import progress_bar
from vinebench.registry import method_entry, parse_method_spec, protocol
from vinebench.synth.presets import PRESETS, Preset


@dataclass
class CellOutcome:
    method: str
    protocol: str
    status: str  # done, reused, missing, failed
    detail: str = ""
    record: dict | None = None
    path: Path | None = None


def get_suite(name: str):
    from vinebench.protocols.suites import SUITES

    if name not in SUITES:
        raise unknown_name(f"unknown suite {name!r}", name, SUITES,
                           "`vinebench suite list` shows them all")
    return SUITES[name]


def why_missing(spec: str) -> str | None:
    """Why the method of a cell cannot run yet (None when it can)."""
    name, variant = parse_method_spec(spec)
    try:
        entry = method_entry(name)
        entry.config_for(variant)
    except UnknownNameError as exc:
        return str(exc).split(" (")[0]
    return None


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


def run_suite(name: str, data: list[Path], out: Path, overwrite: str = "missing",
              quiet: bool = False, seed: int = 0, preset: Preset = PRESETS["default"],
              training: dict | None = None) -> list[CellOutcome]:
    """Every cell of suite `name`; `data` holds at most one store per dataset (others: default).
    `training` holds the RunOptions training fields for the learned methods' cells, which train
    their models first when the model store has none (each distinct model once)."""
    from vinebench.runner import RunOptions, UntrainableError, run

    suite = get_suite(name)
    check_writable(out, "--out")
    stores = stores_by_dataset(data)
    datasets = {proto: protocol(proto).dataset for proto in suite.protocols}
    outcomes = []
    with progress_bar(len(suite.cells()), f"suite {name}", quiet, unit="cell") as advance:
        for spec, proto in suite.cells():
            try:
                reason = why_missing(spec)
                if reason is not None:
                    outcomes.append(CellOutcome(spec, proto, "missing", reason))
                else:
                    learned = method_entry(parse_method_spec(spec)[0]).meta.learned
                    res = run(RunOptions(method=spec, protocol=proto, data=stores.get(datasets[proto]),
                                         out=out, seed=seed, preset=preset, overwrite=overwrite,
                                         quiet=True, **((training or {}) if learned else {})))
                    outcomes.append(CellOutcome(spec, proto, "reused" if res.reused else "done",
                                                record=res.record, path=res.path))
            except UntrainableError as exc:
                outcomes.append(CellOutcome(spec, proto, "missing", str(exc).split(":")[0]))
            except VinebenchError as exc:
                outcomes.append(CellOutcome(spec, proto, "failed", str(exc)))
            advance(1)
    return outcomes
