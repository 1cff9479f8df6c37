"""Checks every cloud passes before a method sees it."""

from __future__ import annotations

import numpy as np

from vinebench.errors import DataError


def clean_cloud(cloud: np.ndarray, where: str) -> tuple[np.ndarray, int]:
    """(cloud without points whose x, y or z is NaN or infinite, number of points dropped).

    An empty cloud, or one with no finite point, is refused with a message naming `where`.
    """
    cloud = np.asarray(cloud, dtype=np.float32)
    if cloud.ndim != 2 or cloud.shape[1] < 3:
        raise DataError(f"{where}: a cloud must be (points, 3+) but has shape {cloud.shape}")
    if len(cloud) == 0:
        raise DataError(f"{where} has no points: re-ingest its source or remove the scan")
    finite = np.isfinite(cloud[:, :3]).all(axis=1)
    kept = int(finite.sum())
    if kept == 0:
        raise DataError(f"{where}: all {len(cloud)} points are NaN or infinite; nothing remains to "
                        "describe: re-ingest its source or remove the scan")
    if kept == len(cloud):
        return cloud, 0
    return cloud[finite], len(cloud) - kept
