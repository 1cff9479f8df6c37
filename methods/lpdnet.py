"""`lpdnet`: LPD-Net (Liu et al., ICCV 2019) on 4,096 points per scan and their local features.

Each scan becomes the 4,096 points of `pointnetvlad` (vinebench.methods.pointsample), and each
point gets the ten local features of LPD-Net's preprocessing, computed from its adaptive
neighbourhood and min-max normalised over the cloud (vinebench.methods.lpd_features): a (4096, 13)
input. The network (vinebench.methods.pointnet_nets) follows the original TensorFlow code and has
its parameter count; its descriptor is L2-normalised and ranked by Euclidean distance. There is no
PyTorch port of LPD-Net, so the checkpoints that load are vinebench's own (module names in
vinebench.methods.pointnet_nets). It trains as `pointnetvlad` does (quadruplet tuples, the lazy
quadruplet loss) and, like it, refuses to embed until weights are loaded or trained. This module
does not import torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from vinebench.methods.base import MethodMeta
from vinebench.methods.pointnetvlad import PAPER_TRAINING as POINTNETVLAD_TRAINING
from vinebench.methods.pointnetvlad import PointNetMethod, point_entry
from vinebench.methods.training import QuadrupletSettings


class LPDNetMethod(PointNetMethod):
    def network_input(self, cloud: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """(points, 13) float32: the points, then their ten normalised local features."""
        from vinebench.methods.lpd_features import lpd_input

        return lpd_input(self.sampling(cloud, rng), workers=self._workers())

    def library_part(self, inputs: Sequence[np.ndarray]) -> None:
        """The KD-tree neighbour searches of `network_input` and the network on `inputs` alone:
        each input's 100 nearest neighbours among its distinct points (found again here) for its
        local features, and, where `knn` takes a KD-tree, its cartesian graph's k nearest points.
        What `vinebench bench embed` counts as the searches LPD-Net cannot avoid."""
        import torch

        from vinebench.methods.lpd_features import K_RANGE, neighbours
        from vinebench.methods.pointnet_nets import GRAPH_K
        from vinebench.methods.pointnet_ops import kd_tree_knn, searches_kd_tree

        for points in inputs:
            distinct = np.unique(points[:, :3], axis=0).astype(np.float64)
            neighbours(distinct, min(K_RANGE[-1], len(distinct)), self._workers())
            xyz = torch.from_numpy(np.ascontiguousarray(points[None, :, :3])).to(self.device)
            if searches_kd_tree(xyz):
                kd_tree_knn(xyz, GRAPH_K)

    def _workers(self) -> int:
        return self.config.get("threads") or -1


META = MethodMeta(
    name="lpdnet", family="pointnet", learned=True, dim=256, similarity="euclidean",
    input_kind="points4096", params=19_806_281,
    citation="Liu et al., LPD-Net: 3D Point Cloud Learning for Large-Scale Place Recognition and "
             "Environment Analysis, ICCV 2019",
    description="Ten covariance features per point (adaptive k), T-Nets, feature and cartesian "
                "k=20 graphs, NetVLAD, FC 256, gating, L2; 4,096 points",
)

# The code (train_lpdnet.py) trains as PointNetVLAD's does, on batches of one tuple with 14
# negatives. The reduced recipes keep PointNetVLAD's tuples in smaller chunks: the graph blocks
# hold (clouds, 128, points, 20) edge features, about 14 GB for a chunk of 22 clouds of 4,096
# points on the CPU.
_TUPLES = replace(QuadrupletSettings(), negatives=14)
PAPER_TRAINING = replace(POINTNETVLAD_TRAINING, batch_size=_TUPLES.size, chunk=_TUPLES.size,
                         quadruplets=_TUPLES)

ENTRY = point_entry(META, LPDNetMethod, {"paper": PAPER_TRAINING, "cpu": {"chunk": 4},
                                         "smoke": {"chunk": 4}})
