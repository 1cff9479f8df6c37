"""sensor_msgs/PointCloud2 decoded by field name, datatype and offset with numpy.

A structured dtype (one field per PointField, itemsize = point_step, the message's byte order) is laid
over the data buffer with strides (row_step, point_step), so organised clouds with padded rows,
unaligned offsets (Velodyne's 22-byte XYZIRT) and big-endian data are read without copying per point.
"""

from __future__ import annotations

import numpy as np

from vinebench.errors import DataError

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"

# sensor_msgs/PointField datatypes
DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
DATATYPE_OF: dict[str, int] = {v: k for k, v in DATATYPES.items()}

# Fields read as intensity, first present wins (Velodyne and Ouster: intensity; Livox: intensity or
# reflectivity; older Ouster drivers: signal).
INTENSITY_FIELDS = ("intensity", "reflectivity", "signal", "i")


def cloud_dtype(fields, point_step: int, bigendian: bool, names=None) -> np.dtype:
    """A structured dtype of the named fields (all when `names` is None) over one point."""
    order = ">" if bigendian else "<"
    out_names, formats, offsets = [], [], []
    for f in fields:
        if names is not None and f.name not in names:
            continue
        code = DATATYPES.get(int(f.datatype))
        if code is None:
            raise DataError(f"PointCloud2 field {f.name!r} has unknown datatype {f.datatype}")
        count = max(int(getattr(f, "count", 1) or 1), 1)
        size = np.dtype(code).itemsize * count
        if f.offset + size > point_step:
            raise DataError(f"PointCloud2 field {f.name!r} (offset {f.offset}, {size} bytes) "
                            f"does not fit in point_step {point_step}: the message is corrupt")
        out_names.append(f.name)
        formats.append((order + code, (count,)) if count > 1 else order + code)
        offsets.append(int(f.offset))
    return np.dtype({"names": out_names, "formats": formats, "offsets": offsets,
                     "itemsize": int(point_step)})


def structured_points(msg, names=None) -> np.ndarray:
    """The points of a PointCloud2 as a (height * width,) structured array view."""
    h, w = int(msg.height), int(msg.width)
    step, row = int(msg.point_step), int(msg.row_step)
    dtype = cloud_dtype(msg.fields, step, bool(msg.is_bigendian), names)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h * w == 0:
        return np.zeros(0, dtype=dtype)
    if step <= 0 or row < w * step:
        raise DataError(f"PointCloud2 has point_step {step} and row_step {row} for width {w}: "
                        "the message is corrupt")
    need = (h - 1) * row + w * step
    if data.nbytes < need:
        raise DataError(f"PointCloud2 data has {data.nbytes} bytes, {h} x {w} points of "
                        f"{step} bytes in rows of {row} need {need}: the message is truncated")
    arr = np.ndarray((h, w), dtype=dtype, buffer=data, offset=0, strides=(row, step))
    return arr.reshape(-1) if arr.flags.c_contiguous else arr.ravel()


def xyzi(msg) -> np.ndarray:
    """(N, 4) float32 x, y, z, intensity of a PointCloud2 (intensity 0 when it has none)."""
    names = {f.name for f in msg.fields}
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise DataError(f"PointCloud2 has no field {'/'.join(missing)} (fields: "
                        f"{', '.join(sorted(names)) or 'none'}): not a point cloud with coordinates")
    inten = next((n for n in INTENSITY_FIELDS if n in names), None)
    wanted = {"x", "y", "z"} | ({inten} if inten else set())
    pts = structured_points(msg, wanted)
    out = np.empty((len(pts), 4), dtype=np.float32)
    for j, c in enumerate("xyz"):
        col = pts[c]
        out[:, j] = col if col.ndim == 1 else col[:, 0]
    if inten:
        col = pts[inten]
        out[:, 3] = col if col.ndim == 1 else col[:, 0]
    else:
        out[:, 3] = 0.0
    return out


def clean_points(cloud: np.ndarray) -> tuple[np.ndarray, int]:
    """Drop points with a NaN/infinite coordinate or at exactly (0, 0, 0) (no return); a NaN
    intensity becomes 0. Returns (points, number removed)."""
    xyz = cloud[:, :3]
    ok = np.isfinite(xyz).all(axis=1) & (xyz != 0).any(axis=1)
    removed = int(len(cloud) - ok.sum())
    out = cloud[ok] if removed else cloud
    bad_i = ~np.isfinite(out[:, 3])
    if bad_i.any():
        out = out.copy() if out is cloud else out
        out[bad_i, 3] = 0.0
    return np.ascontiguousarray(out, dtype=np.float32), removed
