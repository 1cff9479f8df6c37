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


def pointwise(conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """A 1 x 1 convolution (C_in -> C_out), or a (1, C_in) one on a single channel, applied to
    channels-last features (..., C_in) -> (..., C_out). It is the convolution over (B, C, N, ...)
    computed as one matrix product, several times faster on CPU."""
    return F.linear(x, conv.weight.flatten(1), conv.bias)


def channel_norm(norm: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """BatchNorm `norm` (2-D or 1-D, with its running statistics and training mode) over every
    position of channels-last features (..., C), as it normalises (B, C, ...) features."""
    c = x.shape[-1]
    flat = x.reshape(-1, c, 1, 1) if isinstance(norm, nn.BatchNorm2d) else x.reshape(-1, c)
    return norm(flat).view(x.shape)


# Inference folds each BatchNorm (then a per-channel affine map of its running statistics) into
# the matrix product before it, and takes ReLU after a max pool (both are monotone), so a layer
# costs one product and no passes over its output for the norm: the same values to float
# rounding. Training, and evaluation with gradients, take the plain layers.


def _folding(norm: nn.Module | None) -> bool:
    return norm is not None and not norm.training and not torch.is_grad_enabled()


def folded(weight: torch.Tensor, bias: torch.Tensor | None,
           norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """(C_out, C_in) weight and bias of an eval-mode BatchNorm applied after x W^T + bias."""
    alpha = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    beta = norm.bias - norm.running_mean * alpha
    return weight * alpha[:, None], beta if bias is None else bias * alpha + beta


def conv_norm(conv: nn.Conv2d, norm: nn.Module | None, x: torch.Tensor,
              relu: bool = False) -> torch.Tensor:
    """norm(pointwise(conv, x)), then ReLU when `relu`; without a norm, the product alone."""
    if _folding(norm):
        y = F.linear(x, *folded(conv.weight.flatten(1), conv.bias, norm))
    elif not torch.is_grad_enabled() and norm is None:
        y = pointwise(conv, x)
    else:
        y = pointwise(conv, x)
        if norm is not None:
            y = channel_norm(norm, y)
        return F.relu(y) if relu else y
    return y.relu_() if relu else y


def max_over_points(conv: nn.Conv2d, norm: nn.Module | None, x: torch.Tensor,
                    dim: int = 1) -> torch.Tensor:
    """relu(norm(pointwise(conv, x))) of channels-last features, max-pooled over axis `dim` (the
    N points of (B, N, C_in), or the k neighbours of (B, N, k, C_in) with dim=2).

    At inference the bias is added after the pool: rounding x + b is monotone in x, so the
    maximum of the sums is the sum at the maximum, bit for bit, and the products' output is
    written once, without the bias broadcast into it first.
    """
    if torch.is_grad_enabled() or (norm is not None and norm.training):
        return conv_norm(conv, norm, x, relu=True).amax(dim=dim)
    weight, bias = conv.weight.flatten(1), conv.bias
    if norm is not None:
        weight, bias = folded(weight, bias, norm)
    pooled = F.linear(x, weight).amax(dim=dim)
    if bias is not None:
        pooled += bias
    return pooled.relu_()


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
        if _folding(self.bn1):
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


def knn(points: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, k) indices of each point's k nearest points in (B, N, C), itself included.

    Points in 3-D on the CPU go to a KD-tree (scipy), which ranks exact float64 distances and is
    several times faster there than ranking N^2 scores. Otherwise each row is ranked by
    |b|^2 - 2 a.b, the squared distance less the row's constant |a|^2, KNN_ROWS rows of one cloud
    at a time (each row's scores and ranking are its own: a block of rows stays in cache and bounds
    memory). Which of several equidistant points is taken can differ between the two.
    """
    if points.device.type == "cpu" and points.shape[2] <= 3:
        return _kd_tree_knn(points, k)
    out = []
    for p in points:
        squares = (p * p).sum(dim=1)[None, :]
        out.append(torch.cat([torch.addmm(squares, p[s:s + KNN_ROWS], p.T, alpha=-2).topk(
            k, dim=1, largest=False).indices for s in range(0, len(p), KNN_ROWS)]))
    return torch.stack(out)


KNN_ROWS = 512  # rows of a cloud ranked at once by `knn`


def _kd_tree_knn(points: torch.Tensor, k: int) -> torch.Tensor:
    import numpy as np
    from scipy.spatial import cKDTree

    clouds = points.detach().to(torch.float64).numpy()
    workers = torch.get_num_threads()
    index = [cKDTree(c).query(c, k=k, workers=workers)[1].reshape(len(c), k) for c in clouds]
    return torch.from_numpy(np.stack(index).astype(np.int64))


def gather_neighbours(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(B, N, C) features at (B, N, k) neighbour indices -> (B, N, k, C), whole rows at a time."""
    b, n, c = x.shape
    rows = flat_rows(index).reshape(-1)
    return x.reshape(b * n, c).index_select(0, rows).view(b, n, index.shape[2], c)


def flat_rows(index: torch.Tensor) -> torch.Tensor:
    """(B, N, k) neighbour indices within each cloud -> (B * N, k) rows of the clouds' points
    laid end to end."""
    b, n, k = index.shape
    return (index + torch.arange(0, b * n, n, device=index.device).view(b, 1, 1)).view(b * n, k)


def edge_terms(x: torch.Tensor, conv: nn.Conv2d,
               norm: nn.Module | None) -> tuple[torch.Tensor, torch.Tensor, bool]:
    """The two per-point terms of an edge convolution (see edge_conv) and whether `norm` is
    folded into them."""
    c = x.shape[2]
    w, bias = conv.weight.flatten(1), conv.bias
    fold = _folding(norm)
    if fold:
        w, bias = folded(w, bias, norm)
    return F.linear(x, w[:, :c] - w[:, c:], bias), F.linear(x, w[:, c:]), fold


def edge_conv(x: torch.Tensor, near: torch.Tensor, conv: nn.Conv2d,
              norm: nn.Module | None = None) -> torch.Tensor:
    """A 1x1 convolution (2C -> C') of the edge features [f_i, f_j - f_i] of (B, N, C) features
    at (B, N, k) neighbour indices -> (B, N, k, C'); given `norm`, then the norm and ReLU.

    With W = [W_c, W_d], an edge gives (W_c - W_d) f_i + W_d f_j + b: both terms are computed per
    point and the second gathered, which spares the convolution over N x k edges.
    """
    own, other, fold = edge_terms(x, conv, norm)
    y = gather_neighbours(other, near).add_(own.unsqueeze(2))
    if fold:
        return y.relu_()
    return y if norm is None else F.relu(channel_norm(norm, y))


NEIGHBOUR_CHUNK = 4096  # points whose edges are made and pooled at once at inference (one cloud)


def pooled_edges(edges, near: torch.Tensor, conv: nn.Conv2d, norm: nn.Module) -> torch.Tensor:
    """max_over_points(conv, norm, e, dim=2) of the (B, N, k, C) edge features e, at inference,
    made and pooled NEIGHBOUR_CHUNK points at a time, never all at once: (B, N, C').

    `edges(points, rows)` gives the (r, k, C) edges of the points `points` (a slice of the B * N
    points laid end to end) from their (r, k) neighbours' rows there (`flat_rows`). The same
    values as the whole tensor gives: each edge's product and each maximum are computed alike.
    """
    b, n, _ = near.shape
    rows = flat_rows(near)
    weight, bias = folded(conv.weight.flatten(1), conv.bias, norm)
    out = torch.empty((b * n, weight.shape[0]), dtype=weight.dtype, device=weight.device)
    for start in range(0, b * n, NEIGHBOUR_CHUNK):
        part = slice(start, start + NEIGHBOUR_CHUNK)
        torch.amax(F.linear(edges(part, rows[part]), weight), dim=1, out=out[part])
    return out.add_(bias).relu_().view(b, n, -1)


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
        pooled = all(_folding(bn) for bn in (self.dg_bn1, self.dg_bn2, self.sn_bn1, self.sn_bn2))
        if pooled:  # inference: edges made and pooled a chunk of points at a time
            own, other, _ = (t.reshape(-1, t.shape[-1]) if torch.is_tensor(t) else t
                             for t in edge_terms(x, self.dg_conv1, self.dg_bn1))
            x = pooled_edges(lambda part, rows: other.index_select(0, rows.reshape(-1)).view(
                *rows.shape, -1).add_(own[part].unsqueeze(1)).relu_(), near, self.dg_conv2,
                self.dg_bn2)
        else:
            x = edge_conv(x, near, self.dg_conv1, self.dg_bn1)                    # (B, N, k, 64)
            x = max_over_points(self.dg_conv2, self.dg_bn2, x, dim=2)
        # cartesian graph: neighbours in xyz (before the input transform), their features; the
        # first 1x1 convolution, its norm and ReLU commute with the gather at inference.
        near = knn(xyz, self.k)
        if pooled:
            h = conv_norm(self.sn_conv1, self.sn_bn1, x, relu=True).reshape(-1, x.shape[2])
            x = pooled_edges(lambda part, rows: h.index_select(0, rows.reshape(-1)).view(
                *rows.shape, -1), near, self.sn_conv2, self.sn_bn2)
        else:
            x = gather_neighbours(pointwise(self.sn_conv1, x), near)
            x = F.relu(channel_norm(self.sn_bn1, x))
            x = max_over_points(self.sn_conv2, self.sn_bn2, x, dim=2)
        x = conv_norm(self.conv3, None, x, relu=True)
        x = conv_norm(self.conv4, None, x, relu=True)
        x = conv_norm(self.conv5, None, x, relu=True)
        return F.normalize(x, dim=2)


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
