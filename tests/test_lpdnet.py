"""LPD-Net: the local features on shapes with known answers, the adaptive neighbourhood, the network."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vinebench.errors import DataError
from vinebench.methods.lpd_features import (EIGEN_FLOOR, FEATURES, K_RANGE, covariances, descending,
                                            dimensionality, entropy, local_features, lpd_input,
                                            neighbours, normalise, prefix_extremes)
from vinebench.methods.pointnet_nets import build_network
from vinebench.methods.pointnet_ops import edge_conv, gather_neighbours, knn, normalised_
from vinebench.registry import build_method, resolve_method

F = {name: i for i, name in enumerate(FEATURES)}

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def grid(*axes: np.ndarray) -> np.ndarray:
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(axes))


def shape_of_neighbourhoods(xyz: np.ndarray) -> np.ndarray:
    """(N, 3) linearity, planarity, scattering of each point's chosen neighbourhood."""
    cov = covariances(xyz, neighbours(xyz, max(K_RANGE)), K_RANGE)
    dims = dimensionality(descending(np.linalg.eigvalsh(cov)))
    choice = np.argmin(entropy(dims), axis=1)
    return dims[np.arange(len(xyz)), choice]


def test_points_on_a_line_are_linear():
    t = np.linspace(-1, 1, 200)
    line = np.c_[t, 0.5 * t, 0.2 * t] + np.random.default_rng(0).normal(0, 1e-4, (200, 3))
    features, k = local_features(line)
    assert features[:, F["linearity"]].min() > 0.999
    assert shape_of_neighbourhoods(line)[:, 0].min() > 0.999
    assert features[:, F["change_of_curvature"]].max() < 1e-3


def test_points_on_a_plane_are_planar_and_their_normal_is_vertical():
    xy = grid(np.linspace(-1, 1, 30), np.linspace(-1, 1, 30))
    plane = np.c_[xy, np.zeros(len(xy))] + np.random.default_rng(0).normal(0, 1e-4, (len(xy), 3))
    shape = shape_of_neighbourhoods(plane)
    inner = (np.abs(xy) < 0.6).all(axis=1)  # away from the edges, neighbourhoods are discs
    assert shape[inner, 1].min() > 0.9
    features, _ = local_features(plane)
    assert features[:, F["verticality"]].min() > 0.999
    wall = grid(np.arange(5.0), np.arange(5.0))
    wall = np.c_[wall[:, 0], np.zeros(25), wall[:, 1]]  # the x-z plane: a horizontal normal
    assert local_features(wall, ks=(25,))[0][:, F["verticality"]].max() < 1e-9


def test_an_isotropic_blob_scatters_and_has_the_textbook_values():
    cube = grid(*[np.arange(3.0)] * 3)  # 27 lattice points: one neighbourhood, isotropic
    features, k = local_features(cube, ks=(27,))
    lam = (2 / 3) * 27 / 26  # each axis: variance 2/3 of {0, 1, 2}, with the sample divisor 26
    assert (k == 27).all()
    np.testing.assert_allclose(features[0, [F["change_of_curvature"], F["omnivariance"]]], 1 / 3)
    np.testing.assert_allclose(features[0, F["eigenentropy"]], np.log(3))
    np.testing.assert_allclose(features[0, F["linearity"]], 0, atol=1e-12)
    np.testing.assert_allclose(features[0, F["local_density"]], 3 * 27 / (4 * np.pi * lam**3))
    np.testing.assert_allclose(features[0, F["scattering_2d"]], 2 * lam)
    np.testing.assert_allclose(features[0, F["linearity_2d"]], 1)
    cov = covariances(cube, neighbours(cube, 27), (27,))
    np.testing.assert_allclose(dimensionality(descending(np.linalg.eigvalsh(cov)))[0, 0],
                               [0, 0, 1], atol=1e-12)


def test_height_features_of_a_vertical_line():
    z = np.arange(20) * 0.01
    features, _ = local_features(np.c_[np.zeros(20), np.zeros(20), z], ks=(20,))
    np.testing.assert_allclose(features[:, F["max_height_difference"]], 0.19)
    np.testing.assert_allclose(features[:, F["height_variance"]], np.var(z))
    np.testing.assert_allclose(features[:, F["verticality"]], 0, atol=1e-9)  # the normal lies flat
    assert np.isfinite(features).all()  # l2 = l3 = 0: floored, not infinite
    np.testing.assert_allclose(features[:, F["local_density"]],
                               3 * 20 / (4 * np.pi * np.var(z) * 20 / 19 * EIGEN_FLOOR**2))


def test_the_neighbourhood_size_is_the_one_of_minimum_entropy():
    rng = np.random.default_rng(0)
    # a 20-point line far from a blob: only k = 20 keeps the neighbourhood a pure line
    line = np.c_[np.arange(20) * 0.01, np.zeros(20), np.zeros(20)]
    _, k = local_features(np.r_[line, rng.uniform(-0.25, 0.25, (300, 3)) + [2.0, 0, 0]])
    assert (k[:20] == 20).all()
    # a long line with five points off it near its middle: the more line, the purer
    line = np.c_[np.linspace(-1, 1, 201), np.zeros(201), np.zeros(201)]
    off = np.array([[0.0, 0.03, 0.0], [0.0, -0.03, 0.01], [0.01, 0.0, 0.03], [-0.01, 0.0, -0.03],
                    [0.0, 0.02, -0.02]])
    _, k = local_features(np.r_[line, off])
    assert (k[95:106] == 100).all()
    # 60 line points and three off it, inside a shell of scattered points: k = 60 takes the whole
    # line, k = 70 the first scattered points
    line = np.c_[(np.arange(60) - 29.5) * 0.01, np.zeros(60), np.zeros(60)]
    off = np.array([[0.005, 0.02, 0.0], [-0.005, -0.015, 0.01], [0.015, 0.0, -0.02]])
    d = rng.normal(size=(400, 3))
    shell = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.4, 0.6, (400, 1))
    _, k = local_features(np.r_[line, off, shell])
    assert (k[25:35] == 60).all()


def reference_features(xyz: np.ndarray, ks=K_RANGE) -> tuple[np.ndarray, np.ndarray]:
    """One point and one k at a time, as the original preprocessing loops (with the floor and the
    unsigned verticality of vinebench)."""
    order = np.argsort(((xyz[:, None] - xyz[None]) ** 2).sum(-1), axis=1, kind="stable")
    out, chosen = [], []
    for i in range(len(xyz)):
        best = None
        for k in ks:
            nb = xyz[order[i, :k]]
            cov = np.cov(nb.T)
            lam = np.maximum(np.sort(np.linalg.eigvalsh(cov))[::-1], EIGEN_FLOOR)
            shares = np.array([lam[0] - lam[1], lam[1] - lam[2], lam[2]]) / lam[0]
            e = -sum(s * np.log(s) for s in shares if s > 0)
            if best is None or e < best[0]:
                best = (e, k, nb, cov, lam)
        _, k, nb, cov, lam = best
        w, v = np.linalg.eigh(cov)
        m = np.maximum(np.sort(np.linalg.eigvalsh(cov[:2, :2]))[::-1], EIGEN_FLOOR)
        e = lam / lam.sum()
        out.append([lam[2] / lam.sum(), np.prod(lam) ** (1 / 3) / lam.sum(),
                    (lam[0] - lam[1]) / lam[0], -(e * np.log(e)).sum(),
                    3 * k / (4 * np.pi * np.prod(lam)), m.sum(), m[1] / m[0],
                    np.ptp(nb[:, 2]), np.var(nb[:, 2]), abs(v[2, 0])])
        chosen.append(k)
    return np.array(out), np.array(chosen)


def test_the_vectorised_features_equal_a_point_by_point_computation():
    xyz = np.random.default_rng(4).uniform(-1, 1, (300, 3)) * [1.0, 1.0, 0.3]
    features, k = local_features(xyz)
    want, want_k = reference_features(xyz)
    np.testing.assert_array_equal(k, want_k)
    np.testing.assert_allclose(features, want, rtol=1e-7, atol=1e-12)


def test_features_are_normalised_per_cloud_and_appended_to_the_points():
    xyz = np.random.default_rng(5).uniform(-1, 1, (400, 3)).astype(np.float32)
    x = lpd_input(xyz)
    assert x.shape == (400, 13) and x.dtype == np.float32
    np.testing.assert_array_equal(x[:, :3], xyz)
    np.testing.assert_allclose(x[:, 3:12].min(axis=0), 0, atol=1e-7)
    np.testing.assert_allclose(x[:, 3:12].max(axis=0), 1, atol=1e-6)
    assert 0 <= x[:, 12].min() and x[:, 12].max() <= 1
    raw = np.c_[np.ones((5, 9)), np.linspace(0.2, 0.4, 5)]
    np.testing.assert_array_equal(normalise(raw), np.c_[np.zeros((5, 9)), raw[:, 9]])
    _, k = local_features(xyz[:12])
    assert (k == 12).all()  # smaller than every candidate: the whole cloud
    with pytest.raises(DataError, match="at least 3 distinct points"):
        local_features(xyz[:2])


def test_repeats_that_pad_a_cloud_share_the_features_of_their_point():
    xyz = np.random.default_rng(6).uniform(-1, 1, (150, 3)).astype(np.float32)
    padded = np.concatenate([xyz, xyz[np.random.default_rng(7).choice(150, 350)]])
    x = lpd_input(padded)
    np.testing.assert_array_equal(x[:150], lpd_input(xyz))
    np.testing.assert_array_equal(x[150:], x[:150][np.random.default_rng(7).choice(150, 350)])


# ---- the network -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return build_network("lpdnet").eval()


def test_parameter_count_is_the_originals(net):
    n = sum(p.numel() for p in net.parameters())
    assert n == 19_806_281 == resolve_method("lpdnet").entry.meta.params


def test_parameter_names_follow_pointnetvlad_and_the_original_layers(net):
    state = net.state_dict()
    assert state["point_net.stn.conv1.weight"].shape == (64, 1, 1, 3)
    assert state["point_net.stn.bn1.running_mean"].shape == (64,)  # T-Nets with BatchNorm
    assert state["point_net.feature_trans.fc3.weight"].shape == (4096, 256)
    assert state["point_net.conv1.weight"].shape == (64, 1, 1, 13)
    assert state["point_net.dg_conv1.weight"].shape == (64, 128, 1, 1)
    assert state["point_net.sn_conv1.weight"].shape == (64, 64, 1, 1)
    assert state["point_net.conv5.weight"].shape == (1024, 128, 1, 1)
    assert "point_net.bn1.weight" not in state  # the shared MLP has none
    assert state["net_vlad.hidden1_weights"].shape == (65536, 256)


def test_the_edge_convolution_equals_the_convolution_of_explicit_edges():
    torch.manual_seed(1)
    x = torch.randn(2, 50, 8)
    conv = torch.nn.Conv2d(16, 5, 1)
    near = knn(x, 6)
    centre = x.unsqueeze(2).expand(-1, -1, 6, -1)
    explicit = torch.stack([x[b, near[b]] for b in range(2)])              # (B, N, k, C)
    assert torch.equal(gather_neighbours(x, near), explicit)
    edges = torch.cat([centre, explicit - centre], dim=3).permute(0, 3, 1, 2)  # (B, 2C, N, k)
    torch.testing.assert_close(edge_conv(x, near, conv), conv(edges).permute(0, 2, 3, 1),
                               rtol=1e-5, atol=1e-6)
    assert (near[:, :, 0] == torch.arange(50)).all()  # each point is its own nearest


def test_the_method_input_is_the_sampled_points_and_their_features():
    m = build_method("lpdnet", device="cpu", points=256)
    cloud = np.random.default_rng(2).uniform(-30, 30, (5000, 4)).astype(np.float32)
    x = m.network_input(cloud)
    np.testing.assert_array_equal(x, lpd_input(m.sampling(cloud)))
    assert x.shape == (256, 13)


# ---- the fast paths against the plain computations they replace --------------------------------
def plain_covariances(xyz: np.ndarray, index: np.ndarray, ks) -> np.ndarray:
    """The covariances of every prefix from the offsets and their products stacked anew."""
    offsets = np.moveaxis(xyz[index] - xyz[:, None, :], 2, 0)
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    terms = np.concatenate([offsets, np.stack([offsets[i] * offsets[j] for i, j in pairs])])
    sums = np.cumsum(np.add.reduceat(terms, np.array((0, *ks[:-1])), axis=2), axis=2)
    k = np.asarray(ks, dtype=np.float64)
    mean = sums[:3] / k
    cov = np.empty((len(xyz), len(ks), 3, 3))
    for p, (i, j) in enumerate(pairs):
        cov[:, :, i, j] = cov[:, :, j, i] = (sums[3 + p] - k * mean[i] * mean[j]) / (k - 1)
    return cov


def test_the_covariances_and_height_ranges_are_those_of_the_plain_computation():
    # a regular grid, every neighbourhood full of equidistant points, and a scattered cloud
    rng = np.random.default_rng(8)
    for xyz in (grid(np.arange(8.0), np.arange(6.0), np.arange(3.0)) * 0.1,
                rng.uniform(-1, 1, (500, 3)) * [1.0, 1.0, 0.2]):
        index = neighbours(xyz, 100)
        np.testing.assert_array_equal(covariances(xyz, index, K_RANGE),
                                      plain_covariances(xyz, index, K_RANGE))
        z = xyz[index, 2]
        for k_i, k in enumerate(K_RANGE):
            np.testing.assert_array_equal(prefix_extremes(z, K_RANGE, np.maximum)[:, k_i],
                                          z[:, :k].max(axis=1))
            np.testing.assert_array_equal(prefix_extremes(z, K_RANGE, np.minimum)[:, k_i],
                                          z[:, :k].min(axis=1))


def test_prefix_extremes_by_hand():
    values = np.array([[3.0, 1.0, 4.0, 1.0, 5.0, 9.0], [2.0, 7.0, 1.0, 8.0, 2.0, 8.0]])
    np.testing.assert_array_equal(prefix_extremes(values, (2, 4, 6), np.maximum),
                                  [[3, 4, 9], [7, 8, 8]])
    np.testing.assert_array_equal(prefix_extremes(values, (2, 4, 6), np.minimum),
                                  [[1, 1, 1], [2, 1, 1]])


def test_equidistant_neighbours_are_taken_in_the_order_of_today():
    # the origin, four points at distance 1, two at distance 2: the 3 nearest of the origin are
    # itself and two of the four. Which two is each search's own pick among equals, pinned here:
    # the KD-tree's (local features, cartesian graph) and the ranked scores' (feature space).
    xyz = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [2, 0, 0],
                    [0, 2, 0]], dtype=np.float64)
    np.testing.assert_array_equal(neighbours(xyz, 3)[0], [0, 2, 1])
    np.testing.assert_array_equal(neighbours(xyz, 7)[0], [0, 1, 3, 4, 2, 6, 5])
    points = torch.from_numpy(xyz)[None].float()
    assert knn(points, 3)[0, 0].tolist() == [0, 2, 1]
    features = torch.cat([points, torch.zeros(1, 7, 61)], dim=2)  # the same points in 64-D
    assert knn(features, 3)[0, 0].tolist() == [0, 1, 4]
    assert knn(features, 7)[0, 0].tolist() == [0, 1, 4, 2, 3, 6, 5]


def test_the_in_place_normalisation_equals_f_normalize():
    x = torch.randn(2, 7, 5)
    x[1, 3] = 0  # a zero row stays zero, as F.normalize's eps keeps it
    torch.testing.assert_close(normalised_(x.clone(), dim=2), torch.nn.functional.normalize(x, dim=2),
                               rtol=0, atol=0)
    assert torch.equal(normalised_(x.clone(), dim=1), torch.nn.functional.normalize(x, dim=1))
