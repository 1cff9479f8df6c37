"""PointNetVLAD and LPD-Net as torch modules, on clouds of N points (B, N, C).

PointNetVLAD follows the PyTorch port (cattaneod/PointNetVlad-Pytorch, models/PointNetVlad.py)
layer for layer, with its module names and weight shapes, so the port's state dicts load:
`point_net.stn.*` (input T-Net), `point_net.feature_trans.*` (feature T-Net), `point_net.conv1..5`
with `bn1..5`, `net_vlad.*` (NetVLAD, FC, context gating). As in the port, the T-Nets have no
BatchNorm and the shared MLP has, and the 1,024-D point features go to NetVLAD as the last
BatchNorm gives them; the original TensorFlow code has the BatchNorms the other way round and applies
ReLU and a per-point L2 normalisation there. 19,779,145 parameters; the TensorFlow original has
19,784,393: 7,936 more in the T-Nets' BatchNorms, 2,688 fewer in the MLP's.

LPD-Net follows the original TensorFlow code (Suoivy/LPD-net, models/lpd_FNSF.py): T-Nets with
BatchNorm; MLP 13 -> 64 -> 64 with biases and ReLU, no BatchNorm; the feature-space graph block (k
nearest neighbours in the space of the feature-T-Net-transformed 64-D features, edge features
[f_i, f_j - f_i] of the untransformed ones, two 1x1 convolutions 128 -> 64 -> 64 with BatchNorm and
ReLU, max over the neighbours); the cartesian graph block (k nearest neighbours in xyz, their
graph-block features, 64 -> 64 -> 64, max); MLP 64 -> 64 -> 128 -> 1024 with ReLU; each point's
feature L2-normalised; the same NetVLAD head as PointNetVLAD. 19,806,281 parameters, as the
original. There is no PyTorch port of this network to share names with: the names follow
PointNetVLAD's (`point_net.stn`, `point_net.feature_trans`, `point_net.conv1..5`, `net_vlad`) plus
`point_net.dg_conv1/2`, `dg_bn1/2`, `sn_conv1/2`, `sn_bn1/2` for the TensorFlow scopes
DGfeature/dgmlp1-2 and SNfeature/snmlp1-2.

Both networks end in an L2 normalisation of the 256-D descriptor, as the original code does before
its loss and retrieval.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vinebench.methods.pointnet_ops import (channel_norm, conv_norm, edge_conv, edge_terms,
                                              folded, folding, gather_neighbours, knn,
                                              max_over_points, normalised_, pointwise,
                                              pooled_edges, pooled_neighbours)

CLUSTERS = 64
POINT_FEATURES = 1024
OUTPUT_DIM = 256
GRAPH_K = 20


class TNet(nn.Module):
    """A T-Net: shared MLP 64-128-1024, max pool, FC 512-256, FC to a k x k matrix (starts at I).

    Input (B, N, k) points or features. The input T-Net's first layer is a (1, 3) convolution, as in
    the port; every shared layer runs as a matrix product over channels-last points (`pointwise`).
    """

    def __init__(self, k: int = 3, use_bn: bool = True):
        super().__init__()
        self.k = k
        self.use_bn = use_bn
        if k == 3:
            self.conv1 = nn.Conv2d(1, 64, (1, 3))
        else:
            self.conv1 = nn.Conv2d(k, 64, (1, 1))
        self.conv2 = nn.Conv2d(64, 128, (1, 1))
        self.conv3 = nn.Conv2d(128, 1024, (1, 1))
        self.fc1 = nn.Linear(1024, 512)
        self.fc2 = nn.Linear(512, 256)
        self.fc3 = nn.Linear(256, k * k)
        nn.init.zeros_(self.fc3.weight)
        nn.init.zeros_(self.fc3.bias)
        if use_bn:
            self.bn1 = nn.BatchNorm2d(64)
            self.bn2 = nn.BatchNorm2d(128)
            self.bn3 = nn.BatchNorm2d(1024)
            self.bn4 = nn.BatchNorm1d(512)
            self.bn5 = nn.BatchNorm1d(256)

    def _bn(self, name: str) -> nn.Module | None:
        return getattr(self, name) if self.use_bn else None

    def _norm(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return channel_norm(getattr(self, name), x) if self.use_bn else x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = conv_norm(self.conv1, self._bn("bn1"), x, relu=True)
        x = conv_norm(self.conv2, self._bn("bn2"), x, relu=True)
        x = max_over_points(self.conv3, self._bn("bn3"), x)
        x = F.relu(self._norm("bn4", self.fc1(x)))
        x = F.relu(self._norm("bn5", self.fc2(x)))
        eye = torch.eye(self.k, dtype=x.dtype, device=x.device).reshape(1, -1)
        return (self.fc3(x) + eye).view(-1, self.k, self.k)


class GatingContext(nn.Module):
    """Context gating: y * sigmoid(BN(y W))."""

    def __init__(self, dim: int):
        super().__init__()
        self.gating_weights = nn.Parameter(torch.randn(dim, dim) / math.sqrt(dim))
        self.bn1 = nn.BatchNorm1d(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(self.bn1(x @ self.gating_weights))


class NetVLADLoupe(nn.Module):
    """NetVLAD on (B, N, D) point features, FC to `output_dim` without bias, BN, context gating, L2.

    Soft assignment softmax(BN(x W)) to K clusters; residuals sum_i a_ik x_i - (sum_i a_ik) c_k,
    each cluster's L2-normalised, flattened in the port's order (feature-major: index d * K + k),
    L2-normalised again.
    """

    def __init__(self, feature_size: int = POINT_FEATURES, cluster_size: int = CLUSTERS,
                 output_dim: int = OUTPUT_DIM):
        super().__init__()
        self.feature_size = feature_size
        self.cluster_size = cluster_size
        scale = 1 / math.sqrt(feature_size)
        self.cluster_weights = nn.Parameter(torch.randn(feature_size, cluster_size) * scale)
        self.cluster_weights2 = nn.Parameter(torch.randn(1, feature_size, cluster_size) * scale)
        self.hidden1_weights = nn.Parameter(
            torch.randn(cluster_size * feature_size, output_dim) * scale)
        self.bn1 = nn.BatchNorm1d(cluster_size)
        self.bn2 = nn.BatchNorm1d(output_dim)
        self.context_gating = GatingContext(output_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        if folding(self.bn1):
            weight, bias = folded(self.cluster_weights.T, None, self.bn1)
            logits = F.linear(x, weight, bias)
        else:
            logits = self.bn1((x @ self.cluster_weights).reshape(-1, self.cluster_size))
        assign = torch.softmax(logits.view(b, n, self.cluster_size), dim=-1)      # (B, N, K)
        centres = assign.sum(dim=1, keepdim=True) * self.cluster_weights2          # (B, D, K)
        vlad = (assign.transpose(1, 2) @ x).transpose(1, 2) - centres              # (B, D, K)
        vlad = F.normalize(vlad, dim=1).reshape(b, d * self.cluster_size)
        vlad = F.normalize(vlad, dim=1) @ self.hidden1_weights
        return F.normalize(self.context_gating(self.bn2(vlad)), dim=1)


class PointNetFeatures(nn.Module):
    """The port's PointNetfeat: input T-Net, MLP 3-64-64, feature T-Net, MLP 64-64-128-1024 (BN)."""

    def __init__(self):
        super().__init__()
        self.stn = TNet(3, use_bn=False)
        self.feature_trans = TNet(64, use_bn=False)
        self.conv1 = nn.Conv2d(1, 64, (1, 3))
        self.conv2 = nn.Conv2d(64, 64, (1, 1))
        self.conv3 = nn.Conv2d(64, 64, (1, 1))
        self.conv4 = nn.Conv2d(64, 128, (1, 1))
        self.conv5 = nn.Conv2d(128, POINT_FEATURES, (1, 1))
        self.bn1 = nn.BatchNorm2d(64)
        self.bn2 = nn.BatchNorm2d(64)
        self.bn3 = nn.BatchNorm2d(64)
        self.bn4 = nn.BatchNorm2d(128)
        self.bn5 = nn.BatchNorm2d(POINT_FEATURES)

    def forward(self, xyz: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) points -> (B, N, 1024) point features."""
        x = xyz @ self.stn(xyz)
        x = conv_norm(self.conv1, self.bn1, x, relu=True)
        x = conv_norm(self.conv2, self.bn2, x, relu=True)                            # (B, N, 64)
        x = x @ self.feature_trans(x)
        x = conv_norm(self.conv3, self.bn3, x, relu=True)
        x = conv_norm(self.conv4, self.bn4, x, relu=True)
        return conv_norm(self.conv5, self.bn5, x)


class LPDFeatures(nn.Module):
    """LPD-Net's feature network (FN-SF): 13 input channels -> (B, N, 1024) point features."""

    def __init__(self, in_features: int = 10, k: int = GRAPH_K):
        super().__init__()
        self.k = k
        self.stn = TNet(3, use_bn=True)
        self.conv1 = nn.Conv2d(1, 64, (1, 3 + in_features))
        self.conv2 = nn.Conv2d(64, 64, (1, 1))
        self.feature_trans = TNet(64, use_bn=True)
        self.dg_conv1 = nn.Conv2d(128, 64, (1, 1))
        self.dg_bn1 = nn.BatchNorm2d(64)
        self.dg_conv2 = nn.Conv2d(64, 64, (1, 1))
        self.dg_bn2 = nn.BatchNorm2d(64)
        self.sn_conv1 = nn.Conv2d(64, 64, (1, 1))
        self.sn_bn1 = nn.BatchNorm2d(64)
        self.sn_conv2 = nn.Conv2d(64, 64, (1, 1))
        self.sn_bn2 = nn.BatchNorm2d(64)
        self.conv3 = nn.Conv2d(64, 64, (1, 1))
        self.conv4 = nn.Conv2d(64, 128, (1, 1))
        self.conv5 = nn.Conv2d(128, POINT_FEATURES, (1, 1))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 13): xyz, then the ten local features -> (B, N, 1024) point features."""
        xyz, local = points[..., :3], points[..., 3:]
        x = torch.cat([xyz @ self.stn(xyz), local], dim=2)
        x = conv_norm(self.conv1, None, x, relu=True)
        x = conv_norm(self.conv2, None, x, relu=True)                            # (B, N, 64)
        # feature-space graph: neighbours in the transformed space, edges of the untransformed
        near = knn(x @ self.feature_trans(x), self.k)
        pooled = all(folding(bn) for bn in (self.dg_bn1, self.dg_bn2, self.sn_bn1, self.sn_bn2))
        if pooled:  # inference: edges made and pooled a chunk of points at a time
            own, other, _ = (t.reshape(-1, t.shape[-1]) if torch.is_tensor(t) else t
                             for t in edge_terms(x, self.dg_conv1, self.dg_bn1))
            x = pooled_edges(lambda part, rows: other.index_select(0, rows.reshape(-1)).view(
                *rows.shape, -1).add_(own[part].unsqueeze(1)).relu_(), near, self.dg_conv2,
                self.dg_bn2)
        else:
            x = edge_conv(x, near, self.dg_conv1, self.dg_bn1)                    # (B, N, k, 64)
            x = max_over_points(self.dg_conv2, self.dg_bn2, x, dim=2)
        # cartesian graph: neighbours in xyz (before the input transform), their features; both
        # 1x1 convolutions (the second before its bias, norm and ReLU) commute with the gather
        # at inference.
        near = knn(xyz, self.k)
        if pooled:
            h = conv_norm(self.sn_conv1, self.sn_bn1, x, relu=True).reshape(-1, x.shape[2])
            weight, bias = folded(self.sn_conv2.weight.flatten(1), self.sn_conv2.bias, self.sn_bn2)
            x = pooled_neighbours(F.linear(h, weight), near).add_(bias).relu_().view(
                *near.shape[:2], -1)
        else:
            x = gather_neighbours(pointwise(self.sn_conv1, x), near)
            x = F.relu(channel_norm(self.sn_bn1, x))
            x = max_over_points(self.sn_conv2, self.sn_bn2, x, dim=2)
        x = conv_norm(self.conv3, None, x, relu=True)
        x = conv_norm(self.conv4, None, x, relu=True)
        x = conv_norm(self.conv5, None, x, relu=True)
        return F.normalize(x, dim=2) if torch.is_grad_enabled() else normalised_(x, dim=2)


class VladNetwork(nn.Module):
    """Point features (`point_net`), then the NetVLAD head (`net_vlad`): (B, N, C) points ->
    (B, 256) L2-normalised descriptors."""

    def __init__(self, point_net: nn.Module):
        super().__init__()
        self.point_net = point_net
        self.net_vlad = NetVLADLoupe()

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.net_vlad(self.point_net(points))


NETWORKS = {"pointnetvlad": PointNetFeatures, "lpdnet": LPDFeatures}


def build_network(name: str) -> VladNetwork:
    """PointNetVLAD on (B, N, 3) points in [-1, 1], or LPD-Net on (B, N, 13) points and features."""
    return VladNetwork(NETWORKS[name]())


class GlobalDescriptor(nn.Module):
    """The trainer's view of a network: forward(batch) -> {"global": its (B, 256) descriptors}."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"global": self.net(x)}
