"""`fpfh`: the mean Fast Point Feature Histogram of a scan (Rusu et al., ICRA 2009), with Open3D.

Pipeline per cloud: voxel_down_sample(voxel); estimate_normals with a hybrid radius / max-nn search;
normals flipped toward +z (without a consistent orientation the features would depend on the sign each
normal happens to get); compute_fpfh_feature with a hybrid search, 33 x M; descriptor = mean over the
M points, L2-normalised, compared by cosine similarity.

Degenerate clouds: a cloud with fewer than `min_points` points after the downsample (an empty cloud
included), or whose features are all zero (every point with too few neighbours), gets the all-zero
descriptor, which the ranking treats as cosine 0 with everything.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from vinebench.interrupts import import_whole
from vinebench.methods.base import MethodEntry, MethodMeta, Progress, embed_each

DIM = 33

META = MethodMeta(
    name="fpfh", family="handcrafted", learned=False, dim=DIM, similarity="cosine",
    citation="Rusu, Blodow and Beetz, Fast Point Feature Histograms (FPFH) for 3D Registration, "
             "ICRA 2009",
    description="Mean FPFH over the voxel-downsampled scan (Open3D), L2-normalised",
)


class FPFH:
    meta = META

    def __init__(self, config: dict[str, Any]):
        self.config = dict(config)

    def network_input(self, cloud: np.ndarray) -> np.ndarray | None:
        """The voxel-downsampled (M, 3) float64 points of one cloud, or None when fewer than
        `min_points` remain (its descriptor is all zero)."""
        o3d = import_whole("open3d")
        c = self.config
        xyz = np.asarray(cloud)[:, :3].astype(np.float64)
        if len(xyz) < int(c["min_points"]):
            return None
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        points = np.asarray(pcd.voxel_down_sample(float(c["voxel"])).points)
        return points if len(points) >= int(c["min_points"]) else None

    def features(self, points: np.ndarray) -> np.ndarray:
        """The (33, M) FPFH features of a `network_input` that is not None: Open3D's normals,
        oriented toward +z, and its FPFH."""
        o3d = import_whole("open3d")
        c = self.config
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(
            radius=float(c["normal_radius"]), max_nn=int(c["normal_max_nn"])))
        pcd.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
        search = o3d.geometry.KDTreeSearchParamHybrid(radius=float(c["feature_radius"]),
                                                      max_nn=int(c["feature_max_nn"]))
        return np.asarray(o3d.pipelines.registration.compute_fpfh_feature(pcd, search).data)

    def describe_points(self, points: np.ndarray | None) -> np.ndarray:
        """The descriptor of a `network_input`."""
        out = np.zeros(DIM, dtype=np.float32)
        if points is None:
            return out
        mean = self.features(points).mean(axis=1)
        norm = np.linalg.norm(mean)
        if norm > 0:
            out[:] = mean / norm
        return out

    def describe(self, cloud: np.ndarray) -> np.ndarray:
        return self.describe_points(self.network_input(cloud))

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        with self._threads():
            return embed_each(self.describe, clouds, DIM, progress)

    def embed_inputs(self, inputs: Sequence[np.ndarray | None],
                     progress: Progress | None = None) -> np.ndarray:
        with self._threads():
            return embed_each(self.describe_points, inputs, DIM, progress)

    def library_part(self, inputs: Sequence[np.ndarray | None]) -> list[np.ndarray]:
        """The Open3D calls of `embed_inputs` alone (`features` of each input that has points):
        what `vinebench bench embed` counts as the time FPFH cannot avoid."""
        with self._threads():
            return [self.features(p) for p in inputs if p is not None]

    @contextmanager
    def _threads(self):
        o3d = import_whole("open3d")
        # Open3D's thread limit (TBB; OMP_NUM_THREADS is ignored) is process-wide: set it for this call.
        set_threads = getattr(o3d.utility, "set_max_threads", None)
        get_threads = getattr(o3d.utility, "get_max_threads", None)
        previous = get_threads() if get_threads is not None else 0
        if set_threads is not None:
            set_threads(int(self.config["threads"]))
        try:
            yield
        finally:
            if set_threads is not None:
                set_threads(previous)


ENTRY = MethodEntry(
    meta=META, factory=FPFH,
    defaults={"voxel": 0.15, "normal_radius": 0.5, "normal_max_nn": 30, "feature_radius": 0.75,
              "feature_max_nn": 100, "threads": 2, "min_points": 10},
)
