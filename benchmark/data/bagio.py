"""ROS 1 and ROS 2 bags through rosbags: opening, topics by message type, raw messages, decoding.

ROS 1 `.bag` files (plain, bz2 or lz4 chunks; several split files of one recording read as one) and
ROS 2 bags (a folder with metadata.yaml, or a bare .mcap / .db3 file). Messages are read raw and
decoded here: PointCloud2 and NavSatFix with rosbags' typestores, Livox CustomMsg straight from
the bytes (livox.py). Every failure of the container is reported naming the file.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vinebench.data import livox
from vinebench.data.navsatfix import NAVSATFIX
from vinebench.data.pointcloud2 import POINTCLOUD2, xyzi
from vinebench.errors import DataError

ROS2_SUFFIXES = (".mcap", ".db3")

# Message types each sensor's scans may come in, best first.
LIDAR_TYPES: dict[str, tuple[str, ...]] = {
    "velodyne": (POINTCLOUD2,),
    "ouster": (POINTCLOUD2,),
    "livox": (livox.LIVOX2, livox.LIVOX1, POINTCLOUD2),
}
GNSS_TYPES = (NAVSATFIX,)
# Words in topic names that tell the sensors apart when a type alone is ambiguous.
TOPIC_HINTS: dict[str, tuple[str, ...]] = {
    "velodyne": ("velodyne", "vlp"),
    "livox": ("livox", "mid360", "mid_360"),
    "ouster": ("os_cloud", "ouster", "os1", "os_node"),
}


def _fix_hint(path: Path) -> str:
    if path.suffix == ".bag":
        return ("the bag is corrupt or truncated: re-copy it, or run `rosbag reindex` on a copy; "
                "--keep-going ingests the other inputs and skips this one")
    return ("the bag is corrupt or truncated: re-copy it (a ROS 2 bag folder needs its "
            "metadata.yaml beside the data files); --keep-going ingests the other inputs and "
            "skips this one")


_KNOWN = (
    (("not indexed", "index looks damaged"),
     "its index (kept at the end of the file) is missing or damaged: the file is truncated or "
     "the recording was not closed"),
    (("end magic",), "it does not end with an MCAP footer: the file is truncated"),
    (("file magic is invalid",), "it does not start like a bag (wrong file magic): it is not a "
                                 "bag of this kind, or its start is damaged"),
    (("seems to be empty",), "the file is empty"),
    (("truncated record", "got only"), "a record ends early: the file is truncated"),
)


def _explain(exc: BaseException) -> str:
    parts = []
    for a in exc.args:
        parts.extend(str(x) for x in a) if isinstance(a, tuple) else parts.append(str(a))
    text = " ".join(parts).strip() or type(exc).__name__
    low = text.lower()
    for needles, meaning in _KNOWN:
        if any(n in low for n in needles):
            return meaning
    return text.rstrip(".")


def bag_error(path: Path, exc: BaseException, doing: str) -> DataError:
    return DataError(f"{path}: cannot {doing}: {_explain(exc)}; {_fix_hint(path)}")


def is_ros2_folder(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


@dataclass(frozen=True)
class Topic:
    name: str
    msgtype: str
    count: int


class Bag:
    """One recording: a ROS 1 bag (possibly split into several files) or a ROS 2 bag."""

    def __init__(self, paths: Sequence[Path]):
        self.paths = [Path(p) for p in paths]
        if not self.paths:
            raise ValueError("a bag needs at least one path")
        self.ros1 = self.paths[0].suffix == ".bag"
        if not self.ros1 and len(self.paths) != 1:
            raise ValueError("a ROS 2 bag is one folder or file")
        self._readers: list = []

    @property
    def path(self) -> Path:
        return self.paths[0]

    @property
    def storage(self) -> str:
        if self.ros1:
            return "ROS 1 bag"
        p = self.path
        if p.suffix == ".db3" or (p.is_dir() and any(p.glob("*.db3"))):
            return "ROS 2 sqlite3"
        return "ROS 2 MCAP"

    def __enter__(self) -> "Bag":
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        for p in self.paths:
            try:
                reader = Reader1(p) if self.ros1 else Reader2(p)
                reader.open()
            except (KeyboardInterrupt, MemoryError):
                self.close()
                raise
            except Exception as exc:  # noqa: BLE001 - every reader failure means a bad file
                self.close()
                raise bag_error(p, exc, "open the bag") from None
            self._readers.append((p, reader))
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        while self._readers:
            _, reader = self._readers.pop()
            try:
                reader.close()
            except Exception:  # noqa: BLE001 - closing a broken reader must not hide the error
                pass

    def topics(self) -> dict[str, Topic]:
        """Topics of the recording with their message type and count."""
        out: dict[str, Topic] = {}
        for _, reader in self._readers:
            for conn in reader.connections:
                have = out.get(conn.topic)
                count = int(conn.msgcount or 0)
                if have is None:
                    out[conn.topic] = Topic(conn.topic, conn.msgtype, count)
                elif have.msgtype != conn.msgtype:
                    out[conn.topic] = Topic(conn.topic, f"{have.msgtype} | {conn.msgtype}",
                                            have.count + count)
                else:
                    out[conn.topic] = Topic(conn.topic, have.msgtype, have.count + count)
        return out

    def start_ns(self) -> int | None:
        starts = [r.start_time for _, r in self._readers if r.message_count]
        return min(starts) if starts else None

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, bytes]]:
        """(topic, receive time ns, raw bytes) of the given topics, in receive-time order."""
        wanted = set(topics)

        def one(path: Path, reader) -> Iterator[tuple[int, int, str, bytes, Path]]:
            conns = [c for c in reader.connections if c.topic in wanted]
            if not conns:
                return
            try:
                for conn, t, raw in reader.messages(connections=conns):
                    yield t, 0, conn.topic, raw, path
            except (KeyboardInterrupt, MemoryError, GeneratorExit):
                raise
            except Exception as exc:  # noqa: BLE001
                raise bag_error(path, exc, "read its messages") from None

        streams = [one(p, r) for p, r in self._readers]
        merged = streams[0] if len(streams) == 1 else heapq.merge(*streams, key=lambda m: m[0])
        for t, _, topic, raw, _ in merged:
            yield topic, t, raw


def pick_topic(topics: dict[str, Topic], role: str, accepted: Sequence[str], override: str | None,
               hints: Sequence[str], other_hints: Sequence[str], flag: str, where: str) -> Topic:
    """The topic to read for `role` ("lidar" or "GNSS"): the override if given (checked), else the
    one topic of the best accepted type, narrowed by name hints; anything else is an error."""
    def listing(items) -> str:
        return ", ".join(f"{t.name} ({t.msgtype})" for t in items) or "none"

    if override is not None:
        topic = topics.get(override)
        if topic is None:
            raise DataError(f"{where}: has no topic {override!r} ({flag}); its topics are: "
                            f"{listing(topics.values())}")
        if topic.msgtype not in accepted:
            raise DataError(f"{where}: topic {override} is {topic.msgtype}, not a {role} topic "
                            f"({' or '.join(accepted)}): pass a topic of the right type to {flag}")
        return topic
    for msgtype in accepted:
        cands = sorted((t for t in topics.values() if t.msgtype == msgtype), key=lambda t: t.name)
        if not cands:
            continue
        if len(cands) > 1:
            named = [t for t in cands if any(h in t.name.lower() for h in hints)]
            if len(named) == 1:
                return named[0]
            raise DataError(f"{where}: {len(cands)} {msgtype} topics could be the {role}: "
                            f"{', '.join(t.name for t in cands)}; choose one with {flag}")
        topic = cands[0]
        if any(h in topic.name.lower() for h in other_hints) and not any(
                h in topic.name.lower() for h in hints):
            raise DataError(f"{where}: the only {msgtype} topic, {topic.name}, looks like another "
                            f"sensor's: check --sensor, or pass {flag} {topic.name} to use it")
        return topic
    raise DataError(f"{where}: no {role} topic: looked for {' or '.join(accepted)}; its topics "
                    f"are: {listing(topics.values())}")


def header_stamp_ns(raw: bytes | memoryview, ros1: bool) -> int:
    """The header stamp of a message whose first field is a std_msgs/Header, from the raw bytes."""
    if ros1:
        if len(raw) < 12:
            raise DataError(f"message of {len(raw)} bytes is too short for a header")
        _, sec, nsec = struct.unpack_from("<III", raw, 0)
    else:
        if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
            raise DataError("message does not start with a plain CDR header")
        sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
    return sec * 1_000_000_000 + nsec


def decode_cloud(raw: bytes | memoryview, msgtype: str, ros1: bool) -> np.ndarray:
    """(N, 4) float32 x, y, z, intensity of one lidar message (nothing removed yet)."""
    if msgtype in livox.LIVOX_TYPES:
        scan = livox.decode_ros1(raw) if ros1 else livox.decode_cdr(raw)
        return scan.xyzi()
    if msgtype == POINTCLOUD2:
        return xyzi(deserialize(raw, POINTCLOUD2, ros1))
    raise DataError(f"message type {msgtype} is not a point cloud")


def deserialize(raw: bytes | memoryview, msgtype: str, ros1: bool):
    store = livox.typestore(ros1)
    try:
        return store.deserialize_ros1(raw, msgtype) if ros1 else store.deserialize_cdr(raw, msgtype)
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - a message that does not decode is a data error
        raise DataError(f"cannot decode a {msgtype} message ({_explain(exc)})") from None
