"""Writing bags in the datasets' real topic layout, with rosbags: for tests, benchmarks, synthetic twins.

`BagWriter(path, container)` writes a ROS 1 bag ("ros1", "ros1-bz2", "ros1-lz4") or a ROS 2 bag
("mcap", "sqlite3") and serializes NavSatFix, PointCloud2 and Livox CustomMsg messages with rosbags'
typestores. The point layouts of the real drivers are given as numpy dtypes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vinebench.data import livox
from vinebench.data.navsatfix import NAVSATFIX
from vinebench.data.pointcloud2 import DATATYPE_OF, POINTCLOUD2

CONTAINERS = ("ros1", "ros1-bz2", "ros1-lz4", "mcap", "sqlite3")

# Topics of the real recordings (docs/reference.md section 6).
TOPICS = {
    "velodyne": "/velodyne/velodyne_points",
    "livox": "/livox/lidar",
    "ouster": "/os_cloud_node/points",
    "gnss-tempo-vine": "/piksi/navsatfix",
    "gnss-blt": "/gps/fix",
}

# velodyne_pointcloud XYZIRT: 22 bytes, ring and time unaligned.
VELODYNE_DTYPE = np.dtype({"names": ["x", "y", "z", "intensity", "ring", "time"],
                           "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                           "offsets": [0, 4, 8, 12, 16, 18], "itemsize": 22})
# ouster_ros OS1 point: 48 bytes with padding after z.
OUSTER_DTYPE = np.dtype({"names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring",
                                   "ambient", "range"],
                         "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2",
                                     "<u4"],
                         "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32], "itemsize": 48})
# livox_ros_driver2 PointCloud2 (xfer_format 0): x y z intensity tag line timestamp.
LIVOX_PC2_DTYPE = np.dtype({"names": ["x", "y", "z", "intensity", "tag", "line", "timestamp"],
                            "formats": ["<f4", "<f4", "<f4", "<f4", "u1", "u1", "<f8"],
                            "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": 26})


def _header(store, ros1: bool, stamp_ns: int, frame_id: str, seq: int = 0):
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    kw = {"seq": seq} if ros1 else {}
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id, **kw)


def point_fields(dtype: np.dtype, store) -> list:
    """sensor_msgs/PointField entries describing a structured dtype."""
    field_t = store.types["sensor_msgs/msg/PointField"]
    out = []
    for name in dtype.names:
        sub, offset = dtype.fields[name][:2]
        count = int(np.prod(sub.shape)) if sub.shape else 1
        out.append(field_t(name=name, offset=int(offset), datatype=DATATYPE_OF[sub.base.str[1:]],
                           count=count))
    return out


class BagWriter:
    """A new bag at `path` in one of CONTAINERS; use as a context manager."""

    def __init__(self, path: Path | str, container: str = "mcap"):
        if container not in CONTAINERS:
            raise ValueError(f"container {container!r} is not one of {CONTAINERS}")
        self.path = Path(path)
        self.container = container
        self.ros1 = container.startswith("ros1")
        self.store = livox.typestore(self.ros1)
        self._conns: dict[str, object] = {}
        self._seq = 0
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
            if container != "ros1":
                fmt = container.split("-")[1].upper()
                self._writer.set_compression(Writer.CompressionFormat[fmt])
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if container == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)

    def __enter__(self) -> "BagWriter":
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    @property
    def livox_type(self) -> str:
        return livox.LIVOX1 if self.ros1 else livox.LIVOX2

    def write_raw(self, topic: str, msgtype: str, t_ns: int, raw: bytes | memoryview) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._conns[topic] = self._writer.add_connection(topic, msgtype,
                                                                     typestore=self.store)
        self._writer.write(conn, int(t_ns), raw)

    def serialize(self, msg, msgtype: str) -> memoryview:
        if self.ros1:
            return self.store.serialize_ros1(msg, msgtype)
        return self.store.serialize_cdr(msg, msgtype)

    def write_msg(self, topic: str, msgtype: str, t_ns: int, msg) -> None:
        self.write_raw(topic, msgtype, t_ns, self.serialize(msg, msgtype))

    def navsatfix(self, stamp_ns: int, lat: float, lon: float, alt: float = 0.0,
                  status: int = 2, frame_id: str = "gps"):
        t = self.store.types
        self._seq += 1
        return t[NAVSATFIX](
            header=_header(self.store, self.ros1, stamp_ns, frame_id, self._seq),
            status=t["sensor_msgs/msg/NavSatStatus"](status=int(status), service=1),
            latitude=float(lat), longitude=float(lon), altitude=float(alt),
            position_covariance=np.zeros(9, dtype=np.float64), position_covariance_type=0)

    def write_navsatfix(self, topic: str, t_ns: int, lat: float, lon: float, alt: float = 0.0,
                        status: int = 2, stamp_ns: int | None = None) -> None:
        msg = self.navsatfix(t_ns if stamp_ns is None else stamp_ns, lat, lon, alt, status)
        self.write_msg(topic, NAVSATFIX, t_ns, msg)

    def pointcloud2(self, stamp_ns: int, points: np.ndarray, frame_id: str = "lidar",
                    row_pad: int = 0, is_dense: bool | None = None):
        """A PointCloud2 of a structured array: (N,) unorganised or (H, W) organised; rows get
        `row_pad` extra bytes (row_step > width * point_step)."""
        pts = points if points.ndim == 2 else points.reshape(1, -1)
        h, w = pts.shape
        step = pts.dtype.itemsize
        rows = np.zeros((h, w * step + row_pad), dtype=np.uint8)
        if h * w:
            rows[:, :w * step] = np.ascontiguousarray(pts).view(np.uint8).reshape(h, w * step)
        bigendian = any(pts.dtype.fields[n][0].byteorder == ">" for n in pts.dtype.names)
        if is_dense is None:
            coords = [pts[c].astype(np.float64) for c in "xyz" if c in pts.dtype.names]
            is_dense = bool(all(np.isfinite(c).all() for c in coords))
        self._seq += 1
        return self.store.types[POINTCLOUD2](
            header=_header(self.store, self.ros1, stamp_ns, frame_id, self._seq),
            height=h, width=w, fields=point_fields(pts.dtype, self.store),
            is_bigendian=bigendian, point_step=step, row_step=w * step + row_pad,
            data=rows.reshape(-1), is_dense=is_dense)

    def write_pointcloud2(self, topic: str, t_ns: int, points: np.ndarray,
                          stamp_ns: int | None = None, **kw) -> None:
        msg = self.pointcloud2(t_ns if stamp_ns is None else stamp_ns, points, **kw)
        self.write_msg(topic, POINTCLOUD2, t_ns, msg)

    def livox_custom(self, stamp_ns: int, points: np.ndarray, frame_id: str = "livox_frame",
                     lidar_id: int = 0):
        """A CustomMsg object built point by point with rosbags' types (slow; for small tests)."""
        pkg = self.livox_type.split("/")[0]
        cp = self.store.types[f"{pkg}/msg/CustomPoint"]
        objs = [cp(offset_time=int(p["offset_time"]), x=float(p["x"]), y=float(p["y"]),
                   z=float(p["z"]), reflectivity=int(p["reflectivity"]), tag=int(p["tag"]),
                   line=int(p["line"])) for p in points]
        self._seq += 1
        return self.store.types[self.livox_type](
            header=_header(self.store, self.ros1, stamp_ns, frame_id, self._seq),
            timebase=int(stamp_ns), point_num=len(objs), lidar_id=lidar_id,
            rsvd=np.zeros(3, dtype=np.uint8), points=objs)

    def write_livox(self, topic: str, t_ns: int, points: np.ndarray, stamp_ns: int | None = None,
                    fast: bool = True) -> None:
        """Write a Livox CustomMsg of a livox.point_dtype() array; `fast` serializes with numpy
        (byte-identical to rosbags), otherwise through rosbags' message objects."""
        stamp = t_ns if stamp_ns is None else stamp_ns
        if fast:
            self._seq += 1
            raw = (livox.encode_ros1(stamp, points, seq=self._seq) if self.ros1
                   else livox.encode_cdr(stamp, points))
            self.write_raw(topic, self.livox_type, t_ns, raw)
        else:
            self.write_msg(topic, self.livox_type, t_ns, self.livox_custom(stamp, points))
