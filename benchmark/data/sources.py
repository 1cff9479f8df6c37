"""Inputs of an ingest: what a PATH holds (bags, CSV exports), and one interface to read them.

A source is read in two passes: `survey` reads every scan's time (from the raw header bytes, no
cloud is decoded) and every GNSS fix; `clouds` then decodes only the sampled scans. Memory holds the
per-message times and fixes, never more than one cloud at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vinebench.data.bagio import (GNSS_TYPES, LIDAR_TYPES, ROS2_SUFFIXES, TOPIC_HINTS, Bag,
                                  decode_cloud, deserialize, header_stamp_ns, is_ros2_folder,
                                  pick_topic)
from vinebench.data.navsatfix import NAVSATFIX, FixColumns
from vinebench.errors import DataError

Advance = Callable[[int], None]
GNSS_HINTS = ("navsat", "fix", "gps", "gnss")


@dataclass(frozen=True)
class Probe:
    """What a source holds, found without reading its messages."""

    lidar_topic: str
    lidar_type: str
    scans: int
    gnss_topic: str
    fixes: int
    start_ns: int | None


@dataclass
class Survey:
    """Times of every scan and every fix of a source, as read."""

    scan_header_ns: np.ndarray
    scan_log_ns: np.ndarray | None
    fixes: dict  # header_ns, log_ns (or None), status, lat, lon, alt


class BagSource:
    """A ROS 1 or ROS 2 recording."""

    def __init__(self, paths: list[Path]):
        self.paths = [Path(p) for p in paths]
        self.bag = Bag(self.paths)
        self.target = self.paths[0]
        self.storage = self.bag.storage
        extra = f" (+{len(self.paths) - 1} split files)" if len(self.paths) > 1 else ""
        self.name = f"{self.paths[0]}{extra}"
        self.probe_result: Probe | None = None

    def probe(self, sensor: str, lidar_topic: str | None, gnss_topic: str | None) -> Probe:
        others = tuple(h for s, hs in TOPIC_HINTS.items() if s != sensor for h in hs)
        with Bag(self.paths) as bag:
            topics = bag.topics()
            lidar = pick_topic(topics, f"{sensor} lidar", LIDAR_TYPES[sensor], lidar_topic,
                               TOPIC_HINTS[sensor], others, "--lidar-topic", self.name)
            gnss = pick_topic(topics, "GNSS", GNSS_TYPES, gnss_topic, GNSS_HINTS, (),
                              "--gnss-topic", self.name)
            start = bag.start_ns()
        self.probe_result = Probe(lidar.name, lidar.msgtype, lidar.count, gnss.name, gnss.count,
                                  start)
        return self.probe_result

    def _probe(self) -> Probe:
        if self.probe_result is None:
            raise RuntimeError("probe() first")
        return self.probe_result

    def first_fix(self) -> tuple[float, float] | None:
        """(latitude, longitude) of the first usable fix (to tell a site by its position)."""
        p = self._probe()
        with Bag(self.paths) as bag:
            for _, _, raw in bag.messages([p.gnss_topic]):
                msg = deserialize(raw, NAVSATFIX, bag.ros1)
                if msg.status.status >= 0 and (msg.latitude or msg.longitude) and np.isfinite(
                        msg.latitude) and np.isfinite(msg.longitude):
                    return float(msg.latitude), float(msg.longitude)
        return None

    def survey(self, advance: Advance) -> Survey:
        p = self._probe()
        scan_h: list[int] = []
        scan_l: list[int] = []
        fixes = FixColumns.empty()
        with Bag(self.paths) as bag:
            ros1 = bag.ros1
            for topic, t, raw in bag.messages([p.lidar_topic, p.gnss_topic]):
                try:
                    if topic == p.lidar_topic:
                        scan_h.append(header_stamp_ns(raw, ros1))
                        scan_l.append(t)
                    else:
                        fixes.append(deserialize(raw, NAVSATFIX, ros1), t)
                except DataError as exc:
                    k = len(scan_h) if topic == p.lidar_topic else len(fixes)
                    raise DataError(f"{self.name}: message {k} on {topic}: {exc}") from None
                advance(1)
        for topic, listed, read in ((p.lidar_topic, p.scans, len(scan_h)),
                                    (p.gnss_topic, p.fixes, len(fixes))):
            if listed and read != listed:
                raise DataError(f"{self.name}: read {read} messages on {topic} but the bag's index "
                                f"lists {listed}: the bag is corrupt (damaged chunks); re-copy it, "
                                "or leave it out (--keep-going skips it)")
        return Survey(np.asarray(scan_h, dtype=np.int64), np.asarray(scan_l, dtype=np.int64),
                      fixes.arrays())

    def clouds(self, ordinals: np.ndarray, advance: Advance) -> Iterator[tuple[int, np.ndarray]]:
        """(ordinal, (N, 4) float32 cloud) of the wanted scans, in order."""
        p = self._probe()
        wanted = set(int(o) for o in ordinals)
        if not wanted:
            return
        last = max(wanted)
        with Bag(self.paths) as bag:
            for k, (_, _, raw) in enumerate(bag.messages([p.lidar_topic])):
                advance(1)
                if k in wanted:
                    try:
                        cloud = decode_cloud(raw, p.lidar_type, bag.ros1)
                    except DataError as exc:
                        raise DataError(f"{self.name}: scan {k} on {p.lidar_topic}: {exc}") from None
                    yield k, cloud
                if k >= last:
                    break


def _is_csv_tempo(path: Path) -> bool:
    return path.is_dir() and (path / "gps.csv").is_file() and (path / "pointcloud").is_dir()


def _is_csv_blt(path: Path) -> bool:
    return path.is_dir() and (path / "robot0").is_dir() and (
        (path / "robot0" / "gps0").is_dir() or (path / "robot0" / "lidar_3d").is_dir())


def source_of(path: Path):
    """The source a path is itself, or None when it is a folder to look inside."""
    from vinebench.data import csv_export

    if path.is_file():
        if path.suffix == ".bag":
            return BagSource([path])
        if path.suffix in ROS2_SUFFIXES:
            if is_ros2_folder(path.parent):
                return BagSource([path.parent])
            return BagSource([path])
        return None
    if is_ros2_folder(path):
        return BagSource([path])
    if _is_csv_tempo(path):
        return csv_export.TempoCsvRun(path)
    if _is_csv_blt(path):
        return csv_export.BltCsvRecording(path)
    if path.name == "robot0" and _is_csv_blt(path.parent):
        return csv_export.BltCsvRecording(path.parent)
    return None


def discover(paths: list[Path]) -> tuple[list, list[tuple[str, str]]]:
    """Sources under the given paths (each a bag, a bag folder, a CSV export or a folder holding
    them), plus (path, problem) for inputs that are none of these. ROS 1 bags of one recording
    split into name_0.bag, name_1.bag, ... become one source."""
    from vinebench.data.naming import recording_name

    found: list = []
    problems: list[tuple[str, str]] = []
    seen: set[Path] = set()

    def add(src) -> None:
        key = src.target.resolve()
        if key not in seen:
            seen.add(key)
            found.append(src)

    def walk(folder: Path) -> int:
        n = 0
        for child in sorted(folder.iterdir()):
            src = source_of(child)
            if src is not None:
                add(src)
                n += 1
            elif child.is_dir():
                n += walk(child)
        return n

    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise DataError(f"input {path} does not exist: check the path")
        src = source_of(path)
        if src is not None:
            add(src)
        elif path.is_dir():
            if walk(path) == 0:
                problems.append((str(path), "holds no ROS bag (.bag, .mcap, .db3, a ROS 2 bag "
                                            "folder) and no CSV export (gps.csv + pointcloud/, or "
                                            "robot0/gps0 + robot0/lidar_3d)"))
        else:
            problems.append((str(path), "is not a ROS bag (.bag, .mcap, .db3) nor a CSV export "
                                        "folder"))
    # Join split ROS 1 bags: same folder, same recording name.
    groups: dict[tuple[Path, str], list[BagSource]] = {}
    out: list = []
    for src in found:
        if isinstance(src, BagSource) and src.bag.ros1:
            key = (src.target.parent.resolve(), recording_name(src.target))
            if key in groups:
                groups[key].append(src)
                continue
            groups[key] = [src]
        out.append(src)
    merged = []
    for src in out:
        if isinstance(src, BagSource) and src.bag.ros1:
            group = groups[(src.target.parent.resolve(), recording_name(src.target))]
            if len(group) > 1:
                paths_ = sorted((s.target for s in group), key=_split_index)
                src = BagSource(paths_)
        merged.append(src)
    return merged, problems


def _split_index(path: Path) -> tuple[int, str]:
    import re

    m = re.search(r"_(\d+)$", path.stem)
    return (int(m.group(1)) if m else -1, path.name)
