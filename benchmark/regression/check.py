"""`vinebench check`: the regression grid against its baselines, and the invariants of the records.

The grid (vinebench.regression.grid) runs on the tiny twins into a temporary folder, every learned
cell training anew with the smoke recipe into a temporary model store and every scan embedded
anew (no descriptor cache), with one torch thread. Each cell is compared with its baseline record
in results/regression on Recall@1/5/10/25 and Recall@1% (within the cell's tolerance) and on its
query counts (exactly). Before anything runs, the baselines' twins are compared with the twins
this vinebench builds: baselines made on another twin (another generator version, or another
fingerprint on the same processor) are one message saying so and how to refresh them, not a table
of every cell.

Float results depend on the processor (`vinebench.provenance.cpu`): numpy, OpenBLAS and torch pick
their kernels by its instruction set. On another processor a tiny twin of the same generator version
can differ from the baselines' in the last bits of its GNSS positions (its fingerprint differs, its
splits do not), which is a note, not a failure; and a learned cell's smoke training amplifies
last-bit differences, so a learned cell whose baseline ran on another processor is held to
CROSS_CPU_TOLERANCE instead of its own. Measured: on the tiny twins every non-learned cell gives the
same numbers on an Intel Xeon and an AMD EPYC, while MinkLoc3Dv2 on blt_zones gave Recall@1 11.38
and 7.11, and MinkUNeXt and MinkUNeXt-VINE on tempo_livox_run2 moved by one of their 20 queries.

`update=True` writes the baseline of every cell whose numbers or inputs differ from its baseline
(and of every cell without one), leaves the others as they are, so that the diff shows what
changed, and removes baselines of cells no longer in the grid. Without it nothing is written.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vinebench import results
from vinebench.atomic import TMP_MARK
from vinebench.regression.grid import BASELINES, GRID, PRESET, RECIPE, GridCell
from vinebench.regression.invariants import Problem, check_folder

METRICS: tuple[tuple[str, Callable[[dict], float | None]], ...] = (
    ("R@1", lambda r: r["recall_at"][0] if r["recall_at"] else None),
    ("R@5", lambda r: r["recall_at"][4] if r["recall_at"] else None),
    ("R@10", lambda r: r["recall_at"][9] if r["recall_at"] else None),
    ("R@25", lambda r: r["recall_at"][24] if r["recall_at"] else None),
    ("R@1%", lambda r: r["recall_at_1pct"]),
)
COUNTS = ("queries_evaluated", "queries_skipped")
# What a baseline is made from, beside the twin: a difference means the cell must be rewritten.
INPUTS = (("method", "config_hash"), ("method", "weights_hash"), ("protocol", "hash"))
UPDATE = "vinebench check --update"
CROSS_CPU_TOLERANCE = 15.0  # recall points: three of the 20 queries of the smallest learned cells


@dataclass(frozen=True)
class Moved:
    cell: str
    metric: str
    old: float | None
    new: float | None
    tolerance: float

    @property
    def difference(self) -> float | None:
        return None if self.old is None or self.new is None else self.new - self.old


@dataclass
class CheckResult:
    problems: list[Problem] = field(default_factory=list)  # invariants of the records
    other_twin: list[str] = field(default_factory=list)    # baselines made on another twin
    notes: list[str] = field(default_factory=list)         # what a reader should know, no failure
    unmatched: list[str] = field(default_factory=list)     # cells without a baseline, or the reverse
    moved: list[Moved] = field(default_factory=list)
    written: list[Path] = field(default_factory=list)
    removed: list[Path] = field(default_factory=list)
    # each cell run: (its baseline or None, its new record, seconds)
    cells: dict[str, tuple[dict | None, dict, float]] = field(default_factory=dict)
    records_checked: int = 0
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not (self.problems or self.other_twin or self.unmatched or self.moved)


def baseline_path(baselines: Path, dataset: str, cell: GridCell) -> Path:
    return results.record_path(baselines, dataset, cell.protocol, cell.method)


def run_check(root: Path = Path("results"), baselines: Path | None = None, update: bool = False,
              quiet: bool = False, grid: Sequence[GridCell] = GRID,
              data: dict[str, Path] | None = None) -> CheckResult:
    """Check (or with `update`, rewrite) the baselines under `baselines` (default
    `root`/regression) and the invariants of every record under `root`. `data` gives a store per
    dataset in place of its tiny twin (tests)."""
    from vinebench.registry import protocol

    started = time.perf_counter()
    baselines = Path(baselines) if baselines is not None else Path(root) / "regression"
    out = CheckResult()
    datasets = {cell.protocol: protocol(cell.protocol).dataset for cell in grid}
    # a twin per dataset and sensor: a record keys the scans of its protocol's sensor only
    parts = {cell.protocol: (datasets[cell.protocol], protocol(cell.protocol).sensor)
             for cell in grid}
    paths = {cell: baseline_path(baselines, datasets[cell.protocol], cell) for cell in grid}
    kept, unreadable = _baselines(baselines)
    misplaced = [] if update else _misplaced(kept, paths)
    twins = {part: _twin(*part, (data or {}).get(part[0]))
             for part in sorted(set(parts.values()), key=str)}
    if not update:
        out.other_twin, out.notes = _other_twins(kept, twins, baselines)
        if not kept and not unreadable:
            out.unmatched = [f"no baselines in {baselines}: make them with `{UPDATE}`"]
        elif not out.other_twin:  # on another twin every cell differs: its message says it all
            # an unreadable baseline is a problem of the folder (check_folder), not a missing one
            out.unmatched = ([f"{c.name}: no baseline {paths[c]}" for c in grid
                              if paths[c] not in kept and paths[c] not in unreadable]
                             + misplaced
                             + [f"{p}: the baseline of no cell of the grid"
                                for p in sorted(set(kept) - set(paths.values()))])
    if update or (kept and not out.other_twin):
        fresh = _run_grid(grid, twins, parts, quiet)
        out.cells = {cell.name: (kept.get(paths[cell]), record, seconds)
                     for cell, (record, seconds) in fresh.items()}
        for cell, (new, _) in fresh.items():
            old = kept.get(paths[cell])
            if not update:
                out.moved += compare(cell, old, new) if old is not None and _of_cell(old, cell) else []
            elif old is None or _differs(old, new):
                results.save(paths[cell], new)
                out.written.append(paths[cell])
        if update:
            for path in sorted((set(kept) | set(unreadable)) - set(paths.values())):
                _remove_record(path)
                out.removed.append(path)
    refresh = {baselines: UPDATE}
    root = Path(root)
    folders = [root] if root.is_dir() else []
    if baselines.is_dir() and root.resolve() not in [baselines.resolve(), *baselines.resolve().parents]:
        folders.append(baselines)
    for folder in folders:
        out.problems += check_folder(folder, refresh)
        out.records_checked += sum(1 for p in folder.rglob("*.json") if TMP_MARK not in p.name)
    out.seconds = time.perf_counter() - started
    return out


def _of_cell(record: dict, cell: GridCell) -> bool:
    return (record["protocol"]["name"], record["method"]["spec"]) == (cell.protocol, cell.method)


def _misplaced(kept: dict[Path, dict], paths: dict[GridCell, Path]) -> list[str]:
    """A baseline at a cell's path that is the record of another cell (copied there by hand):
    not drift, so not compared."""
    return [f"{paths[cell]} is the baseline of {kept[paths[cell]]['method']['spec']} on protocol "
            f"{kept[paths[cell]]['protocol']['name']}, not of {cell.name}: it was put in the wrong "
            f"place; move it back (or remove it and make the cell's baseline with `{UPDATE}`)"
            for cell in paths if paths[cell] in kept and not _of_cell(kept[paths[cell]], cell)]


def tolerance(cell: GridCell, old: dict, new: dict) -> float:
    """The cell's tolerance; for a learned cell whose baseline ran on another processor (or on one
    not recorded), at least CROSS_CPU_TOLERANCE (see the module doc)."""
    theirs = _cpu_of(old)
    if new["method"].get("kind") == "learned" and (theirs is None or theirs != _cpu_of(new)):
        return max(cell.tolerance, CROSS_CPU_TOLERANCE)
    return cell.tolerance


def compare(cell: GridCell, old: dict, new: dict) -> list[Moved]:
    """The metrics of `new` that moved from `old` by more than the tolerance (`tolerance`)."""
    moved = []
    allowed = tolerance(cell, old, new)
    for name, get in METRICS:
        a, b = get(old), get(new)
        if (a is None) != (b is None) or (a is not None and abs(b - a) > allowed + 1e-9):
            moved.append(Moved(cell.name, name, a, b, allowed))
    for key in COUNTS:
        if old[key] != new[key]:
            moved.append(Moved(cell.name, key.replace("_", " "), old[key], new[key], 0))
    return moved


def _differs(old: dict, new: dict) -> bool:
    """Whether a rewrite of baseline `old` by `new` changes anything the check reads."""
    same_numbers = all(get(old) == get(new) for _, get in METRICS) and all(
        old[k] == new[k] for k in COUNTS)
    same_inputs = all(old[s].get(k) == new[s].get(k) for s, k in INPUTS)
    return not (same_numbers and same_inputs and _twin_of(old) == _twin_of(new)
                and _cpu_of(old) == _cpu_of(new))


def _baselines(folder: Path) -> tuple[dict[Path, dict], list[Path]]:
    """The readable baseline records under `folder` by path, and the unreadable ones' paths."""
    kept: dict[Path, dict] = {}
    unreadable: list[Path] = []
    if folder.is_dir():
        for path, record in results.iter_records(folder, on_error=lambda p, e: unreadable.append(p)):
            kept[path] = record
    return kept, unreadable


def _twin(dataset: str, sensor: str | None, data: Path | None) -> tuple[Path, str, object]:
    """The store the cells of a dataset's sensor run on: (folder, the fingerprint of that
    sensor's scans, generator version)."""
    from vinebench.runner import open_data
    from vinebench.synth.presets import PRESETS

    store = open_data(data, dataset, PRESETS[PRESET], sensor=sensor)
    return store.root, store.fingerprint, (store.meta.get("source") or {}).get("version")


def _twin_of(record: dict) -> tuple[str, object]:
    ds = record["dataset"]
    return ds["fingerprint"], (ds.get("source") or {}).get("version")


def _sensor_of(record: dict) -> str | None:
    return (record["protocol"].get("config") or {}).get("sensor")


def _cpu_of(record: dict) -> str | None:
    return (record.get("provenance") or {}).get("cpu")


def _other_twins(kept: dict[Path, dict], twins: dict[str, tuple], baselines: Path
                 ) -> tuple[list[str], list[str]]:
    """Per dataset whose baselines were made on another twin than today's: one failure message
    (another generator version, or another fingerprint on this processor) or one note (another
    fingerprint from another processor, see the module doc)."""
    from vinebench.provenance import cpu

    here = cpu()
    failures, notes = [], []
    for (dataset, sensor), (_, fingerprint, version) in twins.items():
        theirs = {(*_twin_of(r), _cpu_of(r)) for r in kept.values()
                  if (r["dataset"]["name"], _sensor_of(r)) == (dataset, sensor)}
        name = f"{dataset} ({sensor})" if sensor else dataset
        others = sorted({t for t in theirs if t[:2] != (fingerprint, version)}, key=str)
        foreign = [t for t in others if t[1] == version and t[2] != here]
        refused = [t for t in others if t not in foreign]
        if refused:
            was = "; ".join(f"fingerprint {f}, generator version {v}"
                            for f, v in sorted({t[:2] for t in refused}, key=str))
            failures.append(f"the baselines of {name} in {baselines} were made on another {PRESET} "
                            f"twin ({was}) than this vinebench builds (fingerprint {fingerprint}, "
                            f"generator version {version}): refresh them with `{UPDATE}` and commit "
                            f"{baselines}")
        elif foreign:
            was = "; ".join(f"fingerprint {f[:12]} on {c or 'a processor not recorded'}"
                            for f, _, c in foreign)
            notes.append(f"the baselines of {name} were made on another processor ({was}); the "
                         f"{PRESET} twin of the same generator version {version} built here on {here} "
                         f"has fingerprint {fingerprint[:12]}: the cells are compared on it, learned "
                         f"ones within {CROSS_CPU_TOLERANCE:g} recall points")
    return failures, notes


def _run_grid(grid: Sequence[GridCell], twins: dict[tuple, tuple], parts: dict[str, tuple],
              quiet: bool) -> dict[GridCell, tuple[dict, float]]:
    """Each cell's record, made anew in a temporary folder, and the seconds it took."""
    import torch

    from vinebench.progress import progress_bar
    from vinebench.registry import resolve_method
    from vinebench.runner import RunOptions, run
    from vinebench.synth.presets import PRESETS

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same numbers on any machine load (see tests/conftest.py)
    fresh: dict[GridCell, tuple[dict, float]] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="vinebench-check-") as tmp, \
                progress_bar(len(grid), "check", quiet, unit="cell") as advance:
            for cell in grid:
                learned = resolve_method(cell.method).learned
                training = ({"recipe": RECIPE, "epochs": cell.epochs, "batch_size": cell.batch_size,
                             "models": Path(tmp) / "models"} if learned else {})
                t0 = time.perf_counter()
                res = run(RunOptions(method=cell.method, protocol=cell.protocol,
                                     data=twins[parts[cell.protocol]][0], out=Path(tmp) / "runs",
                                     preset=PRESETS[PRESET], overwrite="always", quiet=True,
                                     cache=False, say=lambda s: None, **training))
                fresh[cell] = (results.load(res.path), time.perf_counter() - t0)
                advance(1)
    finally:
        torch.set_num_threads(threads)
    return fresh


def _remove_record(path: Path) -> None:
    for sidecar in results.companion_files(path):
        sidecar.unlink(missing_ok=True)
    path.unlink(missing_ok=True)

