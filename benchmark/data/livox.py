"""Livox CustomMsg (livox_ros_driver2 on ROS 2, livox_ros_driver on ROS 1): types and decoding.

The messages carry one CustomPoint object per return; rosbags would build one Python object per
point, so scans are decoded straight from the serialized bytes with a numpy structured view:
packed 19-byte points in ROS 1, 20-byte strided points (CDR alignment) in ROS 2.
"""

from __future__ import annotations

import struct
from functools import lru_cache

import numpy as np

from vinebench.errors import DataError

LIVOX2 = "livox_ros_driver2/msg/CustomMsg"
LIVOX1 = "livox_ros_driver/msg/CustomMsg"
LIVOX_TYPES = (LIVOX2, LIVOX1)

CUSTOM_POINT_MSG = """\
uint32 offset_time      # offset time relative to the base time
float32 x               # X axis, unit:m
float32 y               # Y axis, unit:m
float32 z               # Z axis, unit:m
uint8 reflectivity      # reflectivity, 0~255
uint8 tag               # livox tag
uint8 line              # laser number in lidar
"""

CUSTOM_MSG = """\
std_msgs/Header header  # ROS standard message header
uint64 timebase         # The time of first point
uint32 point_num        # Total number of pointclouds
uint8  lidar_id         # Lidar device id number
uint8[3]  rsvd          # Reserved use
CustomPoint[] points    # Pointcloud data
"""

_POINT_FIELDS = {
    "names": ["offset_time", "x", "y", "z", "reflectivity", "tag", "line"],
    "offsets": [0, 4, 8, 12, 16, 17, 18],
}
POINT_SIZE = 19          # bytes of one CustomPoint's fields
CDR_POINT_STRIDE = 20    # CDR pads each point to the 4-byte alignment of the next offset_time


def point_dtype(byteorder: str = "<", itemsize: int = POINT_SIZE) -> np.dtype:
    """The CustomPoint fields as a structured dtype (itemsize 19: the packed ROS 1 layout)."""
    fmts = ["u4", "f4", "f4", "f4", "u1", "u1", "u1"]
    return np.dtype({**_POINT_FIELDS, "formats": [byteorder + f for f in fmts],
                     "itemsize": itemsize})


def livox_types(ros1: bool) -> dict:
    """The rosbags type definitions of CustomPoint and CustomMsg for ROS 1 or ROS 2."""
    from rosbags.typesys import get_types_from_msg

    pkg = "livox_ros_driver" if ros1 else "livox_ros_driver2"
    types = {}
    types.update(get_types_from_msg(CUSTOM_POINT_MSG, f"{pkg}/msg/CustomPoint"))
    types.update(get_types_from_msg(CUSTOM_MSG, f"{pkg}/msg/CustomMsg"))
    return types


@lru_cache(maxsize=2)
def typestore(ros1: bool):
    """ROS 1 Noetic or ROS 2 Humble standard types plus both Livox driver packages."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(livox_types(True))
    store.register(livox_types(False))
    return store


class LivoxScan:
    """A decoded CustomMsg: header stamp (ns), timebase, and the points as a structured array."""

    __slots__ = ("stamp_ns", "frame_id", "timebase", "point_num", "lidar_id", "points")

    def __init__(self, stamp_ns, frame_id, timebase, point_num, lidar_id, points):
        self.stamp_ns = stamp_ns
        self.frame_id = frame_id
        self.timebase = timebase
        self.point_num = point_num
        self.lidar_id = lidar_id
        self.points = points

    def xyzi(self) -> np.ndarray:
        """(N, 4) float32: x, y, z and reflectivity as intensity."""
        out = np.empty((len(self.points), 4), dtype=np.float32)
        out[:, 0] = self.points["x"]
        out[:, 1] = self.points["y"]
        out[:, 2] = self.points["z"]
        out[:, 3] = self.points["reflectivity"]
        return out


def _need(raw, end: int, what: str) -> None:
    if end > len(raw):
        raise DataError(f"Livox CustomMsg is {len(raw)} bytes, too short for its {what} "
                        f"(needs {end}): the message is truncated or not a CustomMsg")


def decode_cdr(raw: bytes | memoryview) -> LivoxScan:
    """Decode a ROS 2 (CDR) livox_ros_driver2/msg/CustomMsg without building point objects."""
    raw = memoryview(raw).cast("B") if not isinstance(raw, bytes) else raw
    if len(raw) < 8 or raw[0] != 0 or raw[1] not in (0, 1):
        raise DataError("Livox CustomMsg does not start with a CDR header (little- or big-endian "
                        "plain CDR): the message is corrupt or not ROS 2 data")
    e = "<" if raw[1] == 1 else ">"

    def align(pos: int, k: int) -> int:  # CDR aligns relative to the payload after 4 bytes
        return 4 + (pos - 4 + k - 1) // k * k

    _need(raw, 16, "header")
    sec, nsec, slen = struct.unpack_from(e + "iII", raw, 4)
    pos = 16 + slen
    _need(raw, pos, "frame id")
    frame_id = bytes(raw[16:16 + max(slen - 1, 0)]).decode("utf-8", "replace")
    pos = align(pos, 8)
    _need(raw, pos + 16, "fields")
    timebase, point_num, lidar_id = struct.unpack_from(e + "QIB", raw, pos)
    pos = align(pos + 16, 4)
    _need(raw, pos + 4, "point count")
    (n,) = struct.unpack_from(e + "I", raw, pos)
    pos += 4
    if n:
        _need(raw, pos + CDR_POINT_STRIDE * (n - 1) + POINT_SIZE, f"{n} points")
        points = np.ndarray((n,), dtype=point_dtype(e), buffer=raw, offset=pos,
                            strides=(CDR_POINT_STRIDE,))
        end = pos + CDR_POINT_STRIDE * (n - 1) + POINT_SIZE
    else:
        points = np.zeros(0, dtype=point_dtype(e))
        end = pos
    if end + 3 < len(raw):
        raise DataError(f"Livox CustomMsg has {len(raw) - end} bytes after its {n} points: "
                        "not a livox_ros_driver2/CustomMsg (or a different version of it)")
    return LivoxScan(sec * 1_000_000_000 + nsec, frame_id, timebase, point_num, lidar_id, points)


def decode_ros1(raw: bytes | memoryview) -> LivoxScan:
    """Decode a ROS 1 livox_ros_driver/CustomMsg without building point objects."""
    raw = memoryview(raw).cast("B") if not isinstance(raw, bytes) else raw
    _need(raw, 16, "header")
    _seq, sec, nsec, slen = struct.unpack_from("<IIII", raw, 0)
    pos = 16 + slen
    _need(raw, pos, "frame id")
    frame_id = bytes(raw[16:pos]).decode("utf-8", "replace")
    _need(raw, pos + 20, "fields")
    timebase, point_num, lidar_id = struct.unpack_from("<QIB", raw, pos)
    pos += 16
    (n,) = struct.unpack_from("<I", raw, pos)
    pos += 4
    end = pos + POINT_SIZE * n
    _need(raw, end, f"{n} points")
    if end != len(raw):
        raise DataError(f"Livox CustomMsg has {len(raw) - end} bytes after its {n} points: "
                        "not a livox_ros_driver/CustomMsg (or a different version of it)")
    points = np.frombuffer(raw, dtype=point_dtype("<"), count=n, offset=pos)
    return LivoxScan(sec * 1_000_000_000 + nsec, frame_id, timebase, point_num, lidar_id, points)


def points_array(x, y, z, reflectivity=None, offset_time=None, tag=None, line=None
                 ) -> np.ndarray:
    """A point_dtype() array from columns (the fields not given are zero)."""
    n = len(x)
    arr = np.zeros(n, dtype=point_dtype("<"))
    arr["x"], arr["y"], arr["z"] = x, y, z
    if reflectivity is not None:
        arr["reflectivity"] = reflectivity
    if offset_time is not None:
        arr["offset_time"] = offset_time
    if tag is not None:
        arr["tag"] = tag
    if line is not None:
        arr["line"] = line
    return arr


def encode_cdr(stamp_ns: int, points: np.ndarray, frame_id: str = "livox_frame",
               timebase: int | None = None, lidar_id: int = 0) -> bytes:
    """Serialize a livox_ros_driver2 CustomMsg (little-endian CDR) from a point_dtype() array,
    byte for byte what rosbags' serialize_cdr writes, without one Python object per point."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    fid = frame_id.encode() + b"\0"
    head = struct.pack("<BBBBiII", 0, 1, 0, 0, sec, nsec, len(fid)) + fid
    head += b"\0" * ((-(len(head) - 4)) % 8)
    n = len(points)
    head += struct.pack("<QIB3x", int(stamp_ns if timebase is None else timebase), n, lidar_id)
    head += b"\0" * ((-(len(head) - 4)) % 4)
    head += struct.pack("<I", n)
    if n == 0:
        return head
    wide = np.zeros(n, dtype=point_dtype("<", itemsize=CDR_POINT_STRIDE))
    for name in _POINT_FIELDS["names"]:
        wide[name] = points[name]
    return head + wide.tobytes()[:-(CDR_POINT_STRIDE - POINT_SIZE)]


def encode_ros1(stamp_ns: int, points: np.ndarray, frame_id: str = "livox_frame",
                timebase: int | None = None, lidar_id: int = 0, seq: int = 0) -> bytes:
    """Serialize a ROS 1 livox_ros_driver CustomMsg from a point_dtype() array."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    fid = frame_id.encode()
    head = struct.pack("<IIII", seq, sec, nsec, len(fid)) + fid
    n = len(points)
    head += struct.pack("<QIB3xI", int(stamp_ns if timebase is None else timebase), n, lidar_id, n)
    return head + np.ascontiguousarray(points, dtype=point_dtype("<")).tobytes()

