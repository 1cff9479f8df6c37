"""One interface to read an ingest's inputs, and its implementation for ROS bags (the CSV
export's is vinebench.data.csv_export; vinebench.data.discover finds which a path holds).

A source is read in two passes: `survey` reads every scan's time (from the raw header bytes, no
cloud is decoded) and every GNSS fix; `clouds` then decodes only the sampled scans. Memory holds the
per-message times and fixes, never more than one cloud at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vinebench.data.bagio import (GNSS_TYPES, LIDAR_TYPES, TOPIC_HINTS, Bag, decode_cloud,
                                  deserialize, header_stamp_ns, pick_topic)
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
