"""Real data into the dataset store: bags and CSV exports -> sampled, positioned scans.

For each input (a recording): find its lidar and GNSS topics, name it (site, section, campaign, run),
survey it (every scan time, every fix), drop unusable fixes, place scans on the GNSS track, sample
them every `step` metres, then decode only the sampled scans, remove zero and NaN points and stream
them to the store. Runs are written one at a time through write_store, which commits them all at
once at the end (or leaves the store as it was). Everything read, kept and dropped is counted.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vinebench.atomic import TMP_MARK
from vinebench.data.discover import discover
from vinebench.data.gnss import check_zone, zone_of
from vinebench.data.ingest_report import IngestFailed, IngestReport, SourceReport, short_name
from vinebench.data.naming import (Mapping, Names, apply_mapping, complete, load_mapping,
                                   parse_path, recording_name)
from vinebench.data.pointcloud2 import clean_points
from vinebench.data.sampling import DEFAULT_MAX_GAP, plan_run
from vinebench.data.scan_codec import largest_coordinate
from vinebench.data.sources import BagSource
from vinebench.data.store import STORE_FILE, DatasetStore, run_key
from vinebench.data.store_write import RunData, check_writable, write_store, writing
from vinebench.errors import DataError
from vinebench.progress import progress_bar
from vinebench.sites import BLT_SITE_OF_ZONE, DATASETS, SAMPLING_STEP, SENSORS, SITE_ZONES
from vinebench.tempdirs import make_temp_dir


class CloudSpill(Sequence):
    """Clouds appended to a temporary file and read back one at a time (a lazy Sequence); it keeps
    their largest coordinate, which sets the store's coordinate step."""

    def __init__(self, folder: Path):
        self.path = Path(tempfile.mkstemp(prefix="spill-", suffix=".f32", dir=folder)[1])
        self._f = open(self.path, "w+b")
        self._offsets: list[int] = []
        self._counts: list[int] = []
        self.largest = 0.0

    def append(self, cloud: np.ndarray) -> None:
        c = np.ascontiguousarray(cloud, dtype="<f4").reshape(-1, 4)
        self._offsets.append(self._f.seek(0, 2))
        self._counts.append(len(c))
        self.largest = max(self.largest, largest_coordinate(c))
        if c.size:
            self._f.write(memoryview(c).cast("B"))

    def __len__(self) -> int:
        return len(self._counts)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        i %= len(self)
        self._f.flush()
        self._f.seek(self._offsets[i])
        data = self._f.read(self._counts[i] * 16)
        return np.frombuffer(data, dtype="<f4").reshape(-1, 4)

    def close(self) -> None:
        self._f.close()
        self.path.unlink(missing_ok=True)


@dataclass
class _Planned:
    src: object
    names: Names
    rep: SourceReport
    recording: str
    key: str = ""
    zone: int = 0


def ingest(paths: Sequence[Path | str], dataset: str, sensor: str, out: Path | str, *,
           step: float | None = None, lidar_topic: str | None = None,
           gnss_topic: str | None = None, keep_going: bool = False,
           mapping: Path | str | Mapping | None = None, max_gap: float = DEFAULT_MAX_GAP,
           quiet: bool = False, synthetic: bool = False) -> IngestReport:
    """Ingest bags / CSV exports under `paths` into the store at `out` (see the module doc).

    Raises DataError naming the input and the fix for bad input; with keep_going an input that
    fails is skipped and reported instead (IngestFailed when none is left).
    """
    t0 = time.perf_counter()
    if dataset not in DATASETS:
        raise DataError(f"unknown dataset {dataset!r}: use one of {', '.join(DATASETS)}")
    if sensor not in SENSORS[dataset]:
        have = "; ".join(f"{d}: {', '.join(s)}" for d, s in SENSORS.items())
        raise DataError(f"{dataset} has no {sensor} scans ({have}): check --sensor")
    step = SAMPLING_STEP[dataset] if step is None else float(step)
    if not step > 0:
        raise DataError(f"--step must be a positive distance in metres, not {step}")
    if not max_gap > 0:
        raise DataError(f"--max-gap must be a positive time in seconds, not {max_gap}")
    if not paths:
        raise DataError("no input given: pass bags, bag folders or CSV exports to ingest")
    mapping = mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
    out = Path(out)
    _check_out(out)
    report = IngestReport(str(out), dataset, sensor, step)

    def fail(rep: SourceReport, exc: DataError) -> None:
        rep.error = str(exc)
        if not keep_going:
            raise exc
        if rep not in report.sources:
            report.sources.append(rep)

    sources, problems = discover([Path(p) for p in paths])
    for path, why in problems:
        fail(SourceReport(path), DataError(f"{path} {why}"))
    settings = _Settings(dataset, sensor, step, max_gap, lidar_topic, gnss_topic, mapping, quiet,
                         synthetic, keep_going)
    with writing(out):
        old = _open_existing(out, dataset, synthetic)
        report.scans_in_store = 0 if old is None else len(old.table)
        _ingest_sources(sources, old, out, settings, report, fail)
    report.seconds = time.perf_counter() - t0
    return report


@dataclass(frozen=True)
class _Settings:
    dataset: str
    sensor: str
    step: float
    max_gap: float
    lidar_topic: str | None
    gnss_topic: str | None
    mapping: Mapping
    quiet: bool
    synthetic: bool
    keep_going: bool


def _ingest_sources(sources: list, old: DatasetStore | None, out: Path, s: _Settings,
                    report: IngestReport, fail: Callable[[SourceReport, DataError], None]) -> None:
    """Name, place, sample and decode every source, and write them as runs of the store (the
    caller holds the store's lock)."""
    dataset, sensor, step, max_gap, quiet = s.dataset, s.sensor, s.step, s.max_gap, s.quiet
    planned: list[_Planned] = []
    for src in sources:
        rep = SourceReport(src.name, storage=src.storage)
        try:
            probe = src.probe(sensor, s.lidar_topic, s.gnss_topic)
            rep.lidar_topic, rep.gnss_topic = probe.lidar_topic, probe.gnss_topic
            names = apply_mapping(parse_path(src.target), src.target, s.mapping)
            start_s = probe.start_ns / 1e9 if probe.start_ns else None
            names = complete(names, dataset, start_s, src.name)
            if names.site is None:
                names = _site_from_gnss(src, names, dataset)
            planned.append(_Planned(src, names, rep, recording_name(src.target)))
        except DataError as exc:
            fail(rep, exc)
    zones = _zones(old, out)
    _assign_runs(planned, old, sensor)
    for p in planned:
        p.rep.names = {k: getattr(p.names, k) for k in
                       ("site", "section", "campaign", "date", "month", "run")}
        p.rep.names["from"] = dict(p.names.origin)
    _check_distinct(planned)

    runs_meta: dict[str, dict] = {}
    old_runs = dict((old.meta.get("source") or {}).get("runs", {})) if old is not None else {}

    def source_meta() -> dict:
        return {"made_by": "vinebench data ingest", "dataset": dataset,
                "runs": {**old_runs, **runs_meta}}

    spill_root = make_temp_dir(None, "vinebench-ingest-")

    def runs() -> Iterator[RunData]:
        for p in planned:
            report.sources.append(p.rep)
            spill = None
            try:
                zone = zones.get(p.names.site)
                if zone is None:
                    first = p.src.first_fix()
                    if first is None:
                        raise DataError(f"{p.src.name}: no usable GNSS fix, so its UTM zone "
                                        "cannot be told and no scan can be placed")
                    zone = zones[p.names.site] = zone_of(*first)
                p.zone = zone
                spill = CloudSpill(spill_root)
                data = _process(p, spill, sensor, step, max_gap, quiet)
            except DataError as exc:
                if spill is not None:
                    spill.close()
                fail(p.rep, exc)
                continue
            runs_meta[p.key] = {
                "inputs": [str(x) for x in getattr(p.src, "paths", [p.src.target])],
                "recording": p.recording, "storage": p.rep.storage,
                "lidar_topic": p.rep.lidar_topic, "gnss_topic": p.rep.gnss_topic,
                "time_base": p.rep.time_base, "step_m": step, "max_gap_s": max_gap,
                "names_from": dict(p.names.origin), "scans_read": p.rep.scans_read,
                "scans_kept": p.rep.scans_kept,
                "ingested": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            }
            try:
                yield data
            finally:
                spill.close()

    try:
        if not planned:
            raise IngestFailed(_nothing_message(report), report)
        store = write_store(out, dataset, runs(), synthetic=s.synthetic, source=source_meta,
                            strays=report.strays)
    except DataError as exc:
        if isinstance(exc, IngestFailed):
            raise
        if not report.ingested and s.keep_going:
            raise IngestFailed(_nothing_message(report), report) from None
        raise
    finally:
        shutil.rmtree(spill_root, ignore_errors=True)
    report.scans_in_store = len(store.table)
    report.fingerprint = store.fingerprint


def _nothing_message(report: IngestReport) -> str:
    n = len(report.skipped)
    return (f"nothing was ingested into {report.store}: all {n} input(s) failed (listed above); "
            "the store is unchanged")


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise DataError(f"--out {out} is a file, not a folder: pass a folder for the store")


def _open_existing(out: Path, dataset: str, synthetic: bool) -> DatasetStore | None:
    """The store at `out` as it is now (the caller holds its lock), None for a new store."""
    if not (out / STORE_FILE).is_file():
        # A store whose first write was killed holds only scans/ with temporary files in it.
        foreign = [p for p in out.iterdir() if not p.name.startswith(".") and not (
            p.name == "scans" and p.is_dir() and all(TMP_MARK in f.name for f in p.iterdir()))]
        if foreign:
            raise DataError(f"--out {out} is a folder with other files in it, not a dataset "
                            "store: pass a new or empty folder, or an existing store")
        return None
    store = DatasetStore.open(out)
    check_writable(out, store.meta)  # before any input is decoded
    if store.dataset != dataset:
        raise DataError(f"store {out} holds dataset {store.dataset!r}, not {dataset!r}: use "
                        "another --out folder")
    if store.synthetic and not synthetic:
        raise DataError(f"store {out} is a synthetic twin (made by `vinebench data synth`); real "
                        "data must not be mixed into it: pass a new folder as --out")
    return store


def _site_from_gnss(src, names: Names, dataset: str) -> Names:
    first = src.first_fix()
    where = src.name
    if first is None:
        raise DataError(f"{where}: no usable GNSS fix, so neither its site nor any scan position "
                        "can be told")
    zone = zone_of(*first)
    site = BLT_SITE_OF_ZONE.get(zone) if dataset == "blt" else None
    if site is None:
        raise DataError(f"{where}: cannot tell its site: the name says none and its first fix "
                        f"({first[0]:.5f}, {first[1]:.5f}) is in UTM zone {zone}, not one of the "
                        f"{dataset} sites; set site in a --mapping file")
    names.set("site", site, "GNSS")
    return names


def _zones(old: DatasetStore | None, out: Path) -> dict[str, int]:
    """UTM zone of each site: the fixed ones, and those an existing store already uses."""
    zones = dict(SITE_ZONES)
    if old is not None:
        for site, z in old.table.groupby("site")["utm_zone"].unique().items():
            if len(z) > 1:
                raise DataError(f"store {out} holds site {site!r} in several UTM zones "
                                f"({sorted(map(int, z))}): re-create the store")
            if site in zones and zones[site] != int(z[0]):
                raise DataError(f"store {out} holds site {site!r} in UTM zone {int(z[0])}, but "
                                f"{site} is in zone {zones[site]}: re-create the store")
            zones[site] = int(z[0])
    return zones


def _assign_runs(planned: list[_Planned], old: DatasetStore | None, sensor: str) -> None:
    """Give each recording whose names hold no run one: the run an earlier ingest gave the same
    recording (any sensor), else the lowest free runN of its (site, section, campaign), in order
    of start time."""
    old_runs = (old.meta.get("source") or {}).get("runs", {}) if old is not None else {}
    taken: dict[tuple, set[str]] = {}
    by_recording: dict[tuple, str] = {}
    if old is not None:
        for rec in old.table[["site", "section", "campaign", "run", "sensor"]].drop_duplicates(
                ).itertuples(index=False):
            g = (rec.site, rec.section, rec.campaign)
            taken.setdefault(g, set()).add(rec.run)
            info = old_runs.get(run_key(rec.site, rec.section, rec.campaign, rec.run, rec.sensor))
            if info and info.get("recording"):
                by_recording[g + (info["recording"],)] = rec.run
    for p in planned:
        if p.names.run is not None:
            taken.setdefault((p.names.site, p.names.section, p.names.campaign), set()).add(
                p.names.run)
    auto = [p for p in planned if p.names.run is None]
    auto.sort(key=lambda p: (p.src.probe_result.start_ns or 0, p.src.name))
    for p in auto:
        g = (p.names.site, p.names.section, p.names.campaign)
        reuse = by_recording.get(g + (p.recording,))
        if reuse is not None:
            p.names.set("run", reuse, "earlier ingest")
            continue
        used = taken.setdefault(g, set())
        k = 1
        while f"run{k}" in used:
            k += 1
        used.add(f"run{k}")
        by_recording[g + (p.recording,)] = f"run{k}"
        p.names.set("run", f"run{k}", "numbered by start time")
    for p in planned:
        p.key = run_key(p.names.site, p.names.section, p.names.campaign, p.names.run, sensor)
        p.rep.run = p.key


def _check_distinct(planned: list[_Planned]) -> None:
    seen: dict[str, _Planned] = {}
    for p in planned:
        if p.key in seen:
            raise DataError(f"inputs {seen[p.key].src.name} and {p.src.name} are both run "
                            f"{p.key}: name their runs apart (run1, run2 in the folder names) or "
                            "in a --mapping file")
        seen[p.key] = p


def _process(p: _Planned, spill: CloudSpill, sensor: str, step: float, max_gap: float,
             quiet: bool) -> RunData:
    src, rep, names = p.src, p.rep, p.names
    probe = src.probe_result
    where = src.name
    short = short_name(where)
    with progress_bar(probe.scans + probe.fixes, f"survey {short}", quiet, unit="msg") as adv:
        survey = src.survey(adv)
    rep.scans_read = len(survey.scan_header_ns)
    rep.fixes_read = len(survey.fixes["lat"])
    fx = survey.fixes
    usable = (fx["status"] >= 0) & np.isfinite(fx["lon"]) & ((fx["lat"] != 0) | (fx["lon"] != 0))
    check_zone(fx["lon"][usable], p.zone, where, names.site)
    plan = plan_run(survey.scan_header_ns, survey.scan_log_ns, fx, p.zone, step, max_gap, where,
                    probe.lidar_topic, probe.gnss_topic)
    rep.time_base = plan.time_base
    rep.fixes_used = len(plan.track)
    rep.drops = plan.drops
    keep: list[int] = []
    removed = empty = 0
    total = int(plan.ordinals.max()) + 1 if isinstance(src, BagSource) else len(plan.ordinals)
    with progress_bar(total, f"decode {short}", quiet, unit="scan") as adv:
        for j, (_, cloud) in enumerate(src.clouds(plan.ordinals, adv)):
            cloud, n_removed = clean_points(cloud)
            removed += n_removed
            if len(cloud) == 0:
                empty += 1
                continue
            spill.append(cloud)
            keep.append(j)
            rep.points_kept += len(cloud)
    rep.drops.add("scan", "empty after removing zero and NaN points", empty)
    rep.drops.add("point", "zero or NaN coordinates (of sampled scans)", removed)
    if not keep:
        raise DataError(f"{where}: all {len(plan.ordinals)} sampled scans on {probe.lidar_topic} "
                        "are empty after removing zero and NaN points: check --sensor and "
                        "--lidar-topic")
    idx = np.asarray(keep, dtype=np.int64)
    t_ns = plan.t_ns[idx]
    rows = pd.DataFrame({
        "scan_id": [f"{p.key}-{int(t)}" for t in t_ns],
        "site": names.site, "section": names.section, "campaign": names.campaign,
        "date": names.date, "month": int(names.month), "run": names.run, "sensor": sensor,
        "timestamp": t_ns / 1e9, "easting": plan.easting[idx], "northing": plan.northing[idx],
        "utm_zone": int(p.zone), "fix_status": plan.status[idx].astype(np.int64),
    })
    rep.scans_kept = len(rows)
    return RunData(rows, spill, spill.largest)
