"""Generate a twin: write its bags, ingest them with the real ingest, cache the default store.

`generate(dataset, out, preset, seed)` writes `out/bags/...` and the ingested store `out/store`,
built in a temporary sibling folder and renamed into place, so `out` is either complete or absent.
`default_store(dataset, preset, seed)` keeps one built store per (dataset, preset, generator version,
seed) under the cache folder (vinebench.paths.cache_dir(), $VINEBENCH_CACHE): a builder holds a
lock file, builds into a temporary folder and renames it into place; a concurrent caller waits for
the lock and then uses the finished store, and leftovers of an interrupted build are removed by the
next builder. Nothing but a renamed, complete folder is ever opened as a twin.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import signal
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

from vinebench.atomic import build_dir, new_folder
from vinebench.data.store import LOCK_FILE, STORE_FILE, DatasetStore
from vinebench.errors import DataError
from vinebench.locks import exclusive
from vinebench.paths import cache_dir, writable_cache_dir
from vinebench.progress import progress_bar
from vinebench.sites import DATASETS, SENSORS
from vinebench.synth.campaigns import campaigns
from vinebench.synth.presets import Preset, preset as get_preset

GENERATOR = "vinebench.synth"
# Bump whenever a change alters the bags or scans a preset and seed produce (it keys the cache).
GENERATOR_VERSION = 2


def _check(dataset: str) -> None:
    if dataset not in DATASETS:
        raise DataError(f"no synthetic twin of dataset {dataset!r}: use one of {', '.join(DATASETS)}")


def _sensors(dataset: str, sensors: tuple[str, ...] | None) -> tuple[str, ...]:
    """The sensors a build writes: `sensors`, in the dataset's order, or all the dataset's."""
    if sensors is None:
        return SENSORS[dataset]
    unknown = sorted(set(sensors) - set(SENSORS[dataset]))
    if unknown or not sensors:
        raise DataError(f"the {dataset} twin has no sensor {', '.join(unknown) or '(none given)'}: "
                        f"use one or more of {', '.join(SENSORS[dataset])}")
    return tuple(s for s in SENSORS[dataset] if s in sensors)


def _workers(requested: int | None) -> int:
    if requested is not None:
        return max(int(requested), 1)
    env = os.environ.get("VINEBENCH_SYNTH_WORKERS")
    if env:
        return max(int(env), 1)
    return max(min(os.cpu_count() or 1, 8), 1)


def _mp_context():
    """fork where it is safe (Linux, and this process has not started Open3D's threads), which
    also works from scripts without a __main__ guard; spawn otherwise."""
    import sys

    if sys.platform.startswith("linux") and "open3d" not in sys.modules:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _worker_init() -> None:
    """Workers leave Ctrl-C and SIGTERM to the main process, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def simulate_campaigns(dataset: str, root: Path, preset: Preset, seed: int = 0,
                       workers: int | None = None, only: tuple[int, ...] | None = None,
                       sensors: tuple[str, ...] | None = None
                       ) -> Iterator[tuple[int, list[dict]]]:
    """Write the bags of every campaign of the twin (or of the campaign indices `only`) under
    `root`, with the frames of `sensors` (all the dataset's by default), in worker processes;
    yields (campaign index, what each of its runs wrote) as each campaign is done."""
    from vinebench.synth.recorder import write_campaign

    _check(dataset)
    sensors = _sensors(dataset, sensors)
    todo = [c.index for c in campaigns(dataset, seed) if only is None or c.index in only]
    n = min(_workers(workers), len(todo))
    if n <= 1:
        for i in todo:
            yield i, [asdict(r) for r in write_campaign(dataset, i, preset, seed, str(root), 0,
                                                        sensors)]
        return
    # Each worker uses one Embree thread; campaigns are independent tasks.
    pool = ProcessPoolExecutor(n, mp_context=_mp_context(), initializer=_worker_init)
    try:
        futures = {pool.submit(write_campaign, dataset, i, preset, seed, str(root), 1, sensors): i
                   for i in todo}
        for fut in as_completed(futures):
            yield futures[fut], [asdict(r) for r in fut.result()]
    except BaseException:
        # Interrupted (Ctrl-C, SIGTERM) or failed: stop the workers now rather than let them
        # finish their campaigns.
        pool.shutdown(wait=False, cancel_futures=True)
        for child in multiprocessing.active_children():
            child.terminate()
        raise
    finally:
        pool.shutdown(wait=True)


def _mapping_for(root: Path, written: list[dict]):
    """A name mapping for the bags whose path the ingest would read differently from what was
    simulated (only when the user's own folder names say run1 or a date, say); usually empty."""
    from vinebench.data.naming import Mapping, complete, parse_path

    entries = []
    for r in written:
        path = root / r["bag"]
        names = complete(parse_path(path), r["dataset"], None, str(path))
        want = {"campaign": r["campaign"], "date": r["campaign"], "section": r["section"],
                "run": r["run"]}
        got = {k: getattr(names, k) for k in want}
        if r["dataset"] == "blt" and got["run"] is None:
            got["run"] = "run1"  # numbered by the ingest: one recording per campaign
        if got != want:
            entries.append((str(Path(r["bag"]).as_posix()), want))
    return Mapping(None, tuple(entries))


def ingest_bags(dataset: str, bag_root: Path, store_root: Path, written: list[dict], p: Preset,
                quiet: bool = False) -> list[dict]:
    """Ingest the twin's bags with the real ingest, one pass per sensor."""
    from vinebench.data.ingest import ingest

    mapping = _mapping_for(bag_root, written)
    reports = []
    for sensor in SENSORS[dataset]:
        bags = sorted({r["bag"] for r in written if r["frames"].get(sensor)})
        if not bags:
            continue
        paths = [bag_root / b for b in bags]
        rep = ingest(paths, dataset, sensor, store_root, step=p.step[sensor], mapping=mapping,
                     max_gap=p.max_gap, quiet=quiet, synthetic=True)
        reports.append(rep.to_dict())
    return reports


def _stamp_source(store_root: Path, source: dict) -> None:
    """Record what generated the store in its store.json (the fingerprint covers the scans and
    index only, so it is unchanged)."""
    from vinebench.data.store_write import update_meta

    update_meta(store_root, lambda meta: {**meta, "synthetic": True,
                                          "source": {**source, "ingest": meta.get("source", {})}})


def _unstamp_source(store_root: Path) -> None:
    """Give the store back the source its ingest wrote (which a further ingest reads and
    extends), before sensors are added to it; `_stamp_source` then tells both builds."""
    from vinebench.data.store_write import update_meta

    update_meta(store_root, lambda meta: {**meta, "source": (meta.get("source") or {}).get(
        "ingest", {})})


def source_info(dataset: str, p: Preset, seed: int,
                sensors: tuple[str, ...] | None = None) -> dict:
    config = {k: v for k, v in asdict(p).items() if k != "description"}
    return {"kind": "synthetic twin", "generator": GENERATOR, "version": GENERATOR_VERSION,
            "dataset": dataset, "preset": p.name, "seed": int(seed),
            "sensors": list(_sensors(dataset, sensors)),
            "preset_config": json.loads(json.dumps(config, allow_nan=False)),
            "step_m": {s: p.step[s] for s in SENSORS[dataset]},
            "resolution": {s: p.resolution_of(s) for s in SENSORS[dataset]}, "frames": p.frames}


def build(dataset: str, out: Path, p: Preset, seed: int = 0, *,
          workers: int | None = None, quiet: bool = False, keep_bags: bool = True,
          only: tuple[int, ...] | None = None, sensors: tuple[str, ...] | None = None) -> dict:
    """Write bags under out/bags and ingest them into out/store (out must be new or empty), with
    the scans of `sensors` (all the dataset's by default).

    Campaigns are simulated in worker processes; each finished campaign is ingested here while
    the others are still simulated (and its bags deleted at once unless `keep_bags`). Not atomic
    by itself: `generate` and `default_store` build into a temporary folder and rename it.
    """
    _check(dataset)
    out = Path(out)
    t0 = time.perf_counter()
    bag_root = out / "bags"
    written: list[dict] = []
    reports: list[dict] = []
    ingest_s = 0.0
    n = len(only) if only is not None else len(campaigns(dataset, seed))
    with progress_bar(n, f"simulating and ingesting {dataset} ({p.name})", quiet,
                      unit="campaign") as adv:
        for _, batch in simulate_campaigns(dataset, bag_root, p, seed, workers, only, sensors):
            t1 = time.perf_counter()
            reports += ingest_bags(dataset, bag_root, out / "store", batch, p, quiet=True)
            ingest_s += time.perf_counter() - t1
            written += batch
            if not keep_bags:
                for r in batch:
                    target = bag_root / r["bag"]
                    if target.is_dir():
                        shutil.rmtree(target, ignore_errors=True)
                    else:
                        target.unlink(missing_ok=True)
            adv(1)
    if not written:
        raise DataError(f"preset {p.name!r} records no campaign of {dataset}")
    written.sort(key=lambda r: r["bag"])
    total = time.perf_counter() - t0
    info = {**source_info(dataset, p, seed, sensors), "runs": len(written),
            "campaigns": None if only is None else sorted(only),
            "frames_written": {s: sum(r["frames"].get(s, 0) for r in written)
                               for s in _sensors(dataset, sensors)},
            "seconds": round(total, 2), "ingest_s": round(ingest_s, 2),
            "bags_kept": bool(keep_bags)}
    doc = {**info, "written": written, "ingest": reports}
    earlier = _earlier_build(out / "store")
    if earlier is not None:   # sensors added to a twin: the store's source tells both builds
        info, doc = _added(earlier, info), _added(earlier, doc)
    _stamp_source(out / "store", info)
    (out / "synth.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    if not keep_bags:
        shutil.rmtree(bag_root, ignore_errors=True)
    return info


def _earlier_build(store_root: Path) -> dict | None:
    """What an earlier build wrote into the store that this build adds sensors to (its
    synth.json), or None for a new store."""
    try:
        return json.loads((store_root / "synth.json").read_text())
    except FileNotFoundError:
        return None


def _added(earlier: dict, new: dict) -> dict:
    """The description of a twin built as `earlier`, then given the sensors of `new`."""
    sensors = set(earlier.get("sensors") or ()) | set(new["sensors"])
    out = {**new, "sensors": [s for s in SENSORS[new["dataset"]] if s in sensors],
           "runs": earlier.get("runs", 0) + new["runs"],
           "frames_written": {**earlier.get("frames_written", {}), **new["frames_written"]},
           "seconds": round(earlier.get("seconds", 0) + new["seconds"], 2),
           "ingest_s": round(earlier.get("ingest_s", 0) + new["ingest_s"], 2),
           "builds": [*earlier.get("builds", [_build_of(earlier)]), _build_of(new)]}
    for key in ("written", "ingest"):
        if key in new:
            out[key] = [*earlier.get(key, []), *new[key]]
    return out


def _build_of(info: dict) -> dict:
    return {k: info.get(k) for k in ("sensors", "runs", "seconds", "ingest_s")}


def generate(dataset: str, out: Path | str, preset: Preset | str = "default", seed: int = 0, *,
             workers: int | None = None, quiet: bool = False, keep_bags: bool = True,
             only: tuple[int, ...] | None = None,
             sensors: tuple[str, ...] | None = None) -> DatasetStore:
    """`vinebench data synth`: the twin's bags and store under `out`, all or nothing (`only`:
    just these campaign indices, for tests; `sensors`: just these sensors' scans)."""
    _check(dataset)
    p = get_preset(preset)
    out = Path(out)
    with new_folder(out, f".{out.name}.synth-", "--out") as tmp:
        build(dataset, tmp, p, seed, workers=workers, quiet=quiet, keep_bags=keep_bags,
              only=only, sensors=sensors)
    return DatasetStore.open(out / "store")


def cache_key(dataset: str, p: Preset, seed: int) -> str:
    return f"{dataset}-{p.name}-v{GENERATOR_VERSION}-seed{int(seed)}"


def _build_folder(parent: Path, prefix: str) -> Path:
    """A temporary folder to build a twin in, beside where it will be renamed to."""
    return build_dir(parent, prefix, "the synthetic twin")


def _held(target: Path, dataset: str, p: Preset, seed: int) -> tuple[str, ...] | None:
    """The sensors whose scans the cached twin at `target` holds, or None when it is not a
    complete twin of (dataset, preset, seed) of this generator version. A twin built before
    builds could leave sensors out holds them all."""
    try:
        meta = json.loads((target / STORE_FILE).read_text())
    except (OSError, ValueError):
        return None
    src = meta.get("source") or {}
    want = source_info(dataset, p, seed)
    if not (meta.get("dataset") == dataset and src.get("generator") == GENERATOR
            and src.get("version") == GENERATOR_VERSION and src.get("preset") == p.name
            and src.get("seed") == int(seed) and src.get("preset_config") == want["preset_config"]):
        return None
    held = src.get("sensors", SENSORS[dataset])
    return tuple(s for s in SENSORS[dataset] if s in held)


def default_store(dataset: str, preset: Preset | str = "default", seed: int = 0, *,
                  sensors: tuple[str, ...] | None = None, verify: bool = True) -> DatasetStore:
    """The synthetic twin of `dataset` at `preset` with the scans of `sensors` (all the dataset's
    by default), built once into the cache and reused (`verify`: as DatasetStore.open's). The
    cached twin holds the sensors some command asked for: a sensor it lacks is simulated and
    added when a command asks for it, into a copy of the twin that hard-links the scans it
    holds, renamed into place; the scans it held stay as they were. With `sensors` the store is
    seen as holding only theirs (DatasetStore.for_sensors), so its fingerprint is the same
    whichever other sensors the cached twin also holds."""
    _check(dataset)
    p = get_preset(preset)
    wanted = _sensors(dataset, sensors)
    base = cache_dir() / "synth"
    key = cache_key(dataset, p, seed)
    target = base / key
    held = _held(target, dataset, p, seed)
    if held is None or set(wanted) - set(held):
        writable_cache_dir()  # the twin is built there: refuse an unwritable cache before any work
        base.mkdir(parents=True, exist_ok=True)
        with exclusive(base / f".{key}.lock", f"the {dataset} twin that another process is building"):
            held = _held(target, dataset, p, seed)  # a concurrent builder may have finished
            if held is None or set(wanted) - set(held):
                _build_into_cache(dataset, p, seed, base, key, held or (), wanted)
    store = DatasetStore.open(target, verify=verify)
    return store if sensors is None else store.for_sensors(wanted)


def _build_into_cache(dataset: str, p: Preset, seed: int, base: Path, key: str,
                      held: tuple[str, ...], wanted: tuple[str, ...]) -> None:
    """Build the twin `key` with the sensors `wanted` lacks from `held` (the sensors the cached
    twin already holds, which are kept: hard-linked into the new build), then rename it into
    place. Called with the twin's lock held."""
    import sys

    target = base / key
    for stale in base.glob(f".{key}.build-*"):   # an interrupted build's leftovers
        shutil.rmtree(stale, ignore_errors=True)
    if not held and target.exists():             # not a complete twin of this key
        shutil.rmtree(target)
    missing = tuple(s for s in wanted if s not in held)
    tmp = _build_folder(base, f".{key}.build-")
    previous = None
    try:
        if held:
            shutil.copytree(target, tmp / "store", copy_function=os.link,
                            ignore=shutil.ignore_patterns(LOCK_FILE))
            _unstamp_source(tmp / "store")
            said = (f"adding the {', '.join(missing)} scans to the synthetic {dataset} twin "
                    f"(preset {p.name}, seed {seed}) in {target}, which holds the "
                    f"{', '.join(held)} scans")
        else:
            said = (f"building the synthetic {dataset} twin (preset {p.name}, seed {seed}"
                    f"{'' if missing == SENSORS[dataset] else ', ' + ', '.join(missing) + ' scans'}) "
                    f"into {target}")
        # Said on stderr whether it is a terminal or a log (nohup, a batch job, CI), where the
        # progress bar then writes a line every half minute.
        print(f"vinebench: {said}; this happens once", file=sys.stderr, flush=True)
        build(dataset, tmp, p, seed, keep_bags=False, sensors=missing)
        (tmp / "synth.json").replace(tmp / "store" / "synth.json")
        if held:
            previous = _build_folder(base, f".{key}.build-")
            os.replace(target, previous / "store")
        os.replace(tmp / "store", target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if previous is not None:
            shutil.rmtree(previous, ignore_errors=True)
