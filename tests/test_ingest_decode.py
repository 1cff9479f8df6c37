"""Decoding of lidar messages against rosbags' own serializer: PointCloud2 layouts and Livox."""

import numpy as np
import pytest

from vinebench.data import livox
from vinebench.data.bagio import decode_cloud, header_stamp_ns, pick_topic, Topic
from vinebench.data.bagwriter import LIVOX_PC2_DTYPE, OUSTER_DTYPE, VELODYNE_DTYPE, BagWriter
from vinebench.data.pointcloud2 import POINTCLOUD2, clean_points, xyzi
from vinebench.errors import DataError

STAMP = 1_655_200_000 * 10**9 + 123_456_789


class _Serializer(BagWriter):
    """BagWriter's message builders without a file."""

    def __init__(self, ros1: bool):  # noqa: D107 - no writer behind it
        self.ros1 = ros1
        self.store = livox.typestore(ros1)
        self._seq = 0


def _cloud(dtype, n=10, seed=0):
    rng = np.random.default_rng(seed)
    arr = np.zeros(n, dtype=dtype)
    for c in "xyz":
        arr[c] = rng.uniform(-20, 20, n)
    arr["intensity"] = rng.uniform(0, 255, n)
    return arr


@pytest.mark.parametrize("ros1", [False, True])
@pytest.mark.parametrize("dtype", [VELODYNE_DTYPE, OUSTER_DTYPE, LIVOX_PC2_DTYPE],
                         ids=["velodyne-22B", "ouster-48B", "livox-pc2-26B"])
def test_pointcloud2_layouts_decode_by_field_offset(ros1, dtype):
    s = _Serializer(ros1)
    arr = _cloud(dtype)
    raw = s.serialize(s.pointcloud2(STAMP, arr), POINTCLOUD2)
    out = decode_cloud(raw, POINTCLOUD2, ros1)
    expect = np.c_[arr["x"], arr["y"], arr["z"], arr["intensity"]].astype(np.float32)
    assert out.dtype == np.float32 and np.array_equal(out, expect)
    assert header_stamp_ns(raw, ros1) == STAMP


def test_organised_cloud_with_padded_rows_and_nan_returns():
    s = _Serializer(False)
    arr = _cloud(OUSTER_DTYPE, 16 * 8, seed=1).reshape(16, 8)  # 16 rings x 8 columns
    arr["x"][3, 2] = np.nan
    arr["y"][5, 1] = np.nan
    arr["x"][7, :], arr["y"][7, :], arr["z"][7, :] = 0, 0, 0  # a ring of zero returns
    msg = s.pointcloud2(STAMP, arr, row_pad=12)
    assert msg.row_step == 8 * 48 + 12 and msg.height == 16 and not msg.is_dense
    decoded = s.store.deserialize_cdr(s.serialize(msg, POINTCLOUD2), POINTCLOUD2)
    out = xyzi(decoded)
    assert out.shape == (128, 4)
    flat = arr.reshape(-1)
    assert np.array_equal(out[:, 3], flat["intensity"])
    clean, removed = clean_points(out)
    assert removed == 2 + 8 and len(clean) == 118
    assert np.isfinite(clean).all() and (np.abs(clean[:, :3]).sum(axis=1) > 0).all()
    ok = np.isfinite(out[:, :3]).all(1) & (out[:, :3] != 0).any(1)
    assert np.array_equal(clean, out[ok])


def test_big_endian_clouds_decode():
    s = _Serializer(False)
    arr = _cloud(VELODYNE_DTYPE)
    big = arr.astype(VELODYNE_DTYPE.newbyteorder(">"))
    msg = s.pointcloud2(STAMP, big)
    assert msg.is_bigendian
    out = decode_cloud(s.serialize(msg, POINTCLOUD2), POINTCLOUD2, False)
    assert np.array_equal(out[:, 0], arr["x"]) and np.array_equal(out[:, 3], arr["intensity"])


def test_intensity_falls_back_to_reflectivity_and_to_zero():
    s = _Serializer(False)
    dt = np.dtype({"names": ["x", "y", "z", "reflectivity"], "formats": ["<f4"] * 3 + ["<u2"],
                   "offsets": [0, 4, 8, 12], "itemsize": 16})
    arr = np.zeros(3, dt)
    arr["x"], arr["reflectivity"] = [1, 2, 3], [7, 8, 900]
    out = decode_cloud(s.serialize(s.pointcloud2(STAMP, arr), POINTCLOUD2), POINTCLOUD2, False)
    assert out[:, 3].tolist() == [7, 8, 900]
    xyz_only = np.zeros(2, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f8")]))
    xyz_only["z"] = [1.5, 2.5]
    out = decode_cloud(s.serialize(s.pointcloud2(STAMP, xyz_only), POINTCLOUD2), POINTCLOUD2, False)
    assert out[:, 2].tolist() == [1.5, 2.5] and out[:, 3].tolist() == [0, 0]


def test_truncated_or_fieldless_clouds_are_data_errors():
    s = _Serializer(False)
    msg = s.pointcloud2(STAMP, _cloud(VELODYNE_DTYPE, 10))
    msg.data = msg.data[:100]
    with pytest.raises(DataError, match="data has 100 bytes.*truncated"):
        xyzi(msg)
    no_xyz = np.zeros(3, np.dtype([("a", "<f4"), ("b", "<f4")]))
    with pytest.raises(DataError, match="no field x/y/z"):
        xyzi(s.pointcloud2(STAMP, no_xyz))
    with pytest.raises(DataError, match="cannot decode a sensor_msgs/msg/PointCloud2"):
        decode_cloud(b"\x00\x01\x00\x00\x01\x02", POINTCLOUD2, False)


@pytest.mark.parametrize("ros1", [False, True])
@pytest.mark.parametrize("n", [0, 1, 7])
@pytest.mark.parametrize("frame_id", ["livox_frame", "ab", ""])
def test_livox_custom_msg_decodes_from_raw_bytes_like_rosbags(ros1, n, frame_id):
    s = _Serializer(ros1)
    rng = np.random.default_rng(n)
    pts = livox.points_array(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n),
                             rng.integers(0, 256, n), rng.integers(0, 10**6, n), 16, np.arange(n) % 4)
    msg = s.livox_custom(STAMP, pts, frame_id=frame_id, lidar_id=3)
    typ = s.livox_type
    raw = bytes(s.serialize(msg, typ))
    scan = livox.decode_ros1(raw) if ros1 else livox.decode_cdr(raw)
    assert scan.stamp_ns == STAMP and scan.frame_id == frame_id and scan.lidar_id == 3
    assert scan.timebase == STAMP and scan.point_num == n
    for name in ("offset_time", "x", "y", "z", "reflectivity", "tag", "line"):
        assert scan.points[name].tolist() == [getattr(p, name) for p in msg.points]
    assert np.array_equal(decode_cloud(raw, typ, ros1)[:, 3], pts["reflectivity"].astype(np.float32))
    # the numpy encoder writes the same bytes as rosbags
    enc = (livox.encode_ros1(STAMP, pts, frame_id, lidar_id=3, seq=s._seq) if ros1
           else livox.encode_cdr(STAMP, pts, frame_id, lidar_id=3))
    assert enc == raw


def test_livox_decoding_is_vectorised_over_the_buffer():
    pts = livox.points_array(*(np.arange(20000, dtype=np.float32),) * 3)
    raw = livox.encode_cdr(STAMP, pts)
    scan = livox.decode_cdr(raw)
    assert scan.points.base is not None  # a view over the message bytes, not per-point objects
    assert scan.points.strides == (livox.CDR_POINT_STRIDE,)
    assert np.array_equal(scan.xyzi()[:, 1], np.arange(20000, dtype=np.float32))


def test_truncated_livox_messages_are_data_errors():
    pts = livox.points_array(np.ones(5), np.ones(5), np.ones(5))
    raw = livox.encode_cdr(STAMP, pts)
    with pytest.raises(DataError, match="too short for its 5 points"):
        livox.decode_cdr(raw[:-30])
    with pytest.raises(DataError, match="bytes after its 5 points"):
        livox.decode_cdr(raw + b"\0" * 16)
    with pytest.raises(DataError, match="CDR header"):
        livox.decode_cdr(b"\x07\x07" + raw[2:])
    raw1 = livox.encode_ros1(STAMP, pts)
    with pytest.raises(DataError, match="too short"):
        livox.decode_ros1(raw1[:-1])


def _topics(**kw):
    return {name: Topic(name, typ, 10) for name, typ in kw.items()}


def test_topics_are_found_by_type_and_name_hints_and_checked():
    pc2, fix = POINTCLOUD2, "sensor_msgs/msg/NavSatFix"
    topics = {"/velodyne/velodyne_points": Topic("/velodyne/velodyne_points", pc2, 5),
              "/livox/points": Topic("/livox/points", pc2, 5),
              "/livox/lidar": Topic("/livox/lidar", livox.LIVOX2, 5),
              "/piksi/navsatfix": Topic("/piksi/navsatfix", fix, 5)}
    args = ("--lidar-topic", "b.mcap")
    livox_types = (livox.LIVOX2, livox.LIVOX1, pc2)
    assert pick_topic(topics, "livox lidar", livox_types, None, ("livox",), ("velodyne",),
                      *args).name == "/livox/lidar"            # CustomMsg before PointCloud2
    assert pick_topic(topics, "velodyne lidar", (pc2,), None, ("velodyne",), ("livox",),
                      *args).name == "/velodyne/velodyne_points"  # by name among two clouds
    with pytest.raises(DataError, match=r"b.mcap: 2 sensor_msgs/msg/PointCloud2 topics could be "
                                        r"the ouster lidar: /livox/points, /velodyne/velodyne_points;"
                                        r" choose one with --lidar-topic"):
        pick_topic(topics, "ouster lidar", (pc2,), None, ("os_cloud",), (), *args)
    with pytest.raises(DataError, match=r"topic /piksi/navsatfix is sensor_msgs/msg/NavSatFix, "
                                        r"not a velodyne lidar topic"):
        pick_topic(topics, "velodyne lidar", (pc2,), "/piksi/navsatfix", (), (), *args)
    with pytest.raises(DataError, match=r"has no topic '/nope' \(--lidar-topic\); its topics are: "
                                        r"/velodyne/velodyne_points \(sensor_msgs/msg/PointCloud2\)"):
        pick_topic(topics, "velodyne lidar", (pc2,), "/nope", (), (), *args)
    only_livox = {"/livox/points": topics["/livox/points"]}
    with pytest.raises(DataError, match="looks like another sensor's: check --sensor"):
        pick_topic(only_livox, "velodyne lidar", (pc2,), None, ("velodyne",), ("livox",), *args)
    with pytest.raises(DataError, match=r"no GNSS topic: looked for sensor_msgs/msg/NavSatFix"):
        pick_topic(only_livox, "GNSS", (fix,), None, (), (), "--gnss-topic", "b.mcap")
