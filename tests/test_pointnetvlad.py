"""PointNetVLAD's network, the point-network methods (both), and the lazy quadruplet loss."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from perturbed import load_perturbed

from vinebench.bench.embed import random_scans
from vinebench.bench.latency import measure as latency_measure
from vinebench.cli import main
from vinebench.errors import DataError, VinebenchError
from vinebench.hashing import file_hash
from vinebench.methods.learned import build_for_benchmark
from vinebench.methods.lpd_features import lpd_input
from vinebench.methods.pointnet_nets import NetVLADLoupe, TNet, build_network
from vinebench.methods.quadruplet import lazy_quadruplet
from vinebench.registry import build_method, resolve_method

pytestmark = pytest.mark.usefixtures("torch_one_thread")

PAPER = 19_784_393  # the original TensorFlow network
POINT_NETS = ("pointnetvlad", "lpdnet")


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return build_network("pointnetvlad").eval()


def clouds(n: int, points: int = 3000, seed: int = 0) -> list[np.ndarray]:
    return random_scans(n, points, seed)


def trained(name: str, seed: int = 1, **overrides):
    """A method on 256 points whose weights are 'loaded' from a perturbed state dict."""
    return load_perturbed(build_method(name, device="cpu", points=256, **overrides), seed)


# ---- the network -------------------------------------------------------------------------------
def test_parameter_count_is_the_ports_within_a_tenth_of_a_percent_of_the_original(net):
    n = sum(p.numel() for p in net.parameters())
    assert n == 19_779_145 == resolve_method("pointnetvlad").entry.meta.params
    # the port moves BatchNorm from the T-Nets (-7,936) to the shared MLP (+2,688)
    assert n == PAPER - 7_936 + 2_688 and abs(n - PAPER) <= 0.001 * PAPER


def test_parameter_names_and_shapes_are_the_ports(net):
    state = net.state_dict()
    shapes = {
        "point_net.stn.conv1.weight": (64, 1, 1, 3), "point_net.stn.fc3.weight": (9, 256),
        "point_net.feature_trans.conv1.weight": (64, 64, 1, 1),
        "point_net.feature_trans.fc3.bias": (4096,), "point_net.conv1.weight": (64, 1, 1, 3),
        "point_net.conv5.weight": (1024, 128, 1, 1), "point_net.bn5.running_var": (1024,),
        "net_vlad.cluster_weights": (1024, 64), "net_vlad.cluster_weights2": (1, 1024, 64),
        "net_vlad.hidden1_weights": (65536, 256), "net_vlad.bn1.weight": (64,),
        "net_vlad.bn2.bias": (256,), "net_vlad.context_gating.gating_weights": (256, 256),
        "net_vlad.context_gating.bn1.weight": (256,),
    }
    for key, shape in shapes.items():
        assert tuple(state[key].shape) == shape, key
    assert not any(k.startswith("point_net.stn.bn") for k in state)  # the port's T-Nets have none
    assert len([k for k in state if k.endswith("num_batches_tracked")]) == 8


def test_t_nets_start_at_the_identity():
    torch.manual_seed(2)
    with torch.inference_mode():
        t3 = TNet(3, use_bn=True).eval()(torch.randn(2, 50, 3))
        t64 = TNet(64, use_bn=False)(torch.randn(2, 50, 64))
    torch.testing.assert_close(t3, torch.eye(3).expand(2, 3, 3))
    torch.testing.assert_close(t64, torch.eye(64).expand(2, 64, 64))


def test_the_netvlad_head_computes_its_definition():
    torch.manual_seed(3)
    head = NetVLADLoupe(feature_size=5, cluster_size=3, output_dim=4).eval().double()
    x = torch.nn.functional.normalize(torch.randn(2, 7, 5, dtype=torch.float64), dim=2)
    with torch.inference_mode():
        got = head(x)
    bn = 1 / np.sqrt(1 + 1e-5)  # BatchNorm at its initial statistics
    w, c = head.cluster_weights.detach(), head.cluster_weights2.detach()[0]
    h, g = head.hidden1_weights.detach(), head.context_gating.gating_weights.detach()
    want = []
    for cloud in x:
        a = torch.softmax(cloud @ w * bn, dim=1)                                  # (N, K)
        v = torch.stack([(a[:, k:k + 1] * (cloud - c[:, k])).sum(0) for k in range(3)], 1)  # (D, K)
        v = v / v.norm(dim=0)
        v = v.reshape(-1)  # feature-major, as the port flattens
        y = (v / v.norm()) @ h * bn
        y = y * torch.sigmoid(y @ g * bn)
        want.append(y / y.norm())
    torch.testing.assert_close(got, torch.stack(want))


@pytest.mark.parametrize("name", POINT_NETS)
def test_descriptors_are_unit_length_and_ignore_the_point_order(name):
    torch.manual_seed(0)
    net = build_network(name).eval()
    rng = np.random.default_rng(0)
    points = [rng.uniform(-1, 1, (300, 3)).astype(np.float32) for _ in range(2)]
    x = torch.from_numpy(np.stack([lpd_input(p) if name == "lpdnet" else p for p in points]))
    with torch.inference_mode():
        y = net(x)
        shuffled = net(x[:, torch.randperm(300)])
    assert y.shape == (2, 256)
    torch.testing.assert_close(y.norm(dim=1), torch.ones(2))
    torch.testing.assert_close(shuffled, y, rtol=1e-4, atol=1e-5)


# ---- both methods ------------------------------------------------------------------------------
def test_entries_describe_learned_euclidean_256_dimensional_point_methods():
    for name in POINT_NETS:
        entry = resolve_method(name).entry
        meta = entry.meta
        assert (meta.learned, meta.dim, meta.similarity, meta.input_kind) == (True, 256, "euclidean",
                                                                              "points4096")
        assert entry.defaults == {"device": "auto", "batch_size": 8, "threads": None, "points": 4096,
                                  "drop_zero": True, "max_range": 60.0, "seed": 0}
        json.dumps(entry.defaults)


def test_listing_the_point_methods_does_not_import_torch():
    code = ("import sys\n"
            "from vinebench.registry import resolve_method\n"
            "for n in ('pointnetvlad', 'lpdnet'): resolve_method(n).entry\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", POINT_NETS)
def test_embed_refuses_to_run_without_trained_weights(name):
    m = build_method(name, device="cpu", points=256)
    with pytest.raises(VinebenchError, match="has no trained weights: pass --weights PATH"):
        m.embed(clouds(1))


@pytest.mark.parametrize("name", POINT_NETS)
def test_checkpoints_round_trip_and_a_misfit_is_named(name, tmp_path):
    src = trained(name)
    data = clouds(2)
    want = src.embed(data)
    state = src.state_dict()
    small = torch.nn.Parameter(torch.zeros(2))
    adam = torch.optim.Adam([small], lr=5e-5)
    small.grad = torch.ones(2)
    adam.step()
    layouts = {  # as the PyTorch port's training saves it, and from DataParallel
        "port.pth.tar": {"epoch": 3, "iter": 120, "state_dict": state,
                         "optimizer": adam.state_dict()},
        "dp.pth": {f"module.{k}": v for k, v in state.items()}}
    m = build_method(name, device="cpu", points=256)
    for fname, obj in layouts.items():
        torch.save(obj, tmp_path / fname)
        m.load_weights(tmp_path / fname)
        assert m.weights_hash == file_hash(tmp_path / fname)
        np.testing.assert_array_equal(m.embed(data), want)
    m = build_method(name, device="cpu", points=256)
    torch.save({**state, "net_vlad.cluster_weights": torch.zeros(1024, 32)}, tmp_path / "bad.pth")
    with pytest.raises(VinebenchError, match=r"parameter 'net_vlad.cluster_weights' has shape "
                                             r"\(1024, 32\) in the checkpoint, \(1024, 64\)") as info:
        m.load_weights(tmp_path / "bad.pth")
    assert "\n" not in str(info.value) and m.weights_hash is None
    other = "lpdnet" if name == "pointnetvlad" else "pointnetvlad"
    torch.save(build_method(other, device="cpu").state_dict(), tmp_path / "other.pth")
    with pytest.raises(VinebenchError, match=f"does not fit {name}: .*parameter 'point_net\\."):
        m.load_weights(tmp_path / "other.pth")


@pytest.mark.parametrize("name", POINT_NETS)
def test_embedding_is_deterministic_batched_and_reports_progress(name):
    m = trained(name, batch_size=2)
    data = clouds(3, seed=4)
    steps = []
    a = m.embed(data, progress=steps.append)
    assert a.shape == (3, 256) and a.dtype == np.float32 and steps == [2, 1]
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1, rtol=1e-5)
    np.testing.assert_array_equal(m.embed(data), a)
    one_by_one = np.concatenate([m.embed([c]) for c in data])
    np.testing.assert_allclose(one_by_one, a, rtol=1e-4, atol=1e-5)
    assert m.embed([]).shape == (0, 256)
    np.testing.assert_array_equal(m.embed_inputs([m.network_input(c) for c in data]), a)


def test_a_cloud_that_cannot_be_sampled_is_named():
    m = trained("pointnetvlad")
    bad = clouds(1)[0][:5]
    with pytest.raises(DataError, match=r"pointnetvlad, cloud 1: the cloud has 5 usable points"):
        m.embed([clouds(1)[0], bad])
    m = trained("pointnetvlad", batch_size=2)  # in a later batch
    with pytest.raises(DataError, match=r"pointnetvlad, cloud 4: the cloud has 5 usable points"):
        m.embed(clouds(4) + [bad])


def test_the_training_adapter_batches_clouds_and_keeps_gradients():
    m = trained("pointnetvlad")
    data = clouds(3, seed=5)
    x = m.batch(data)
    assert x.shape == (3, 256, 3) and x.dtype == torch.float32
    np.testing.assert_array_equal(x[1].numpy(), m.network_input(data[1]))
    torch.manual_seed(0)
    drawn = m.batch(data, augment=True)
    torch.manual_seed(0)
    torch.testing.assert_close(m.batch(data, augment=True), drawn)  # torch's seed governs it
    assert not torch.equal(drawn, x)
    m.net.train()
    y = m.forward(drawn)
    loss = lazy_quadruplet(y[0:1], y[1:2, None], y[2:3, None], y[1:2])
    loss.backward()
    assert y.shape == (3, 256) and m.net.net_vlad.hidden1_weights.grad is not None
    m.embed(data[:1])
    assert m.net.training  # embed leaves the mode it found


def test_bench_embed_times_the_untrained_networks(tmp_path, zone_store):
    out = tmp_path / "embed.json"
    assert main(["bench", "embed", "--method", "pointnetvlad", "--data", str(zone_store),
                 "--scans", "2", "--output", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["method"] == "pointnetvlad" and row["scans"] == 2
    assert 0 < row["split"]["preprocess"] < row["split"]["network"] and row["bound_s"] > 0
    assert row["unavoidable_s"] > row["split"]["read"] and row["unavoidable_share"] > 0
    m = build_for_benchmark("lpdnet", device="cpu", points=256, no_such_setting=1)
    assert m.weights_hash is None and m.embed(clouds(1)).shape == (1, 256)
    (lat,) = latency_measure(["pointnetvlad"], [2000], device="cpu", warmup=0, repeats=1)
    assert lat["median_ms"] > 0 and lat["voxels"] == 2000


# ---- the lazy quadruplet loss ------------------------------------------------------------------
def test_the_lazy_quadruplet_loss_by_hand():
    q = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    positives = torch.tensor([[[1.0, 0.0], [0.0, 2.0]], [[0.1, 0.0], [0.0, 1.0]]])
    negatives = torch.tensor([[[1.0, 1.0], [0.0, 0.5]], [[3.0, 0.0], [0.0, 3.0]]])
    other = torch.tensor([[1.0, 0.0], [-3.0, -3.0]])
    # tuple 1: closest positive 1; query term max(0.5 + 1 - 2, 0.5 + 1 - 0.25) = 1.25; other
    # term max(0.2 + 1 - 1, 0.2 + 1 - 1.25) = 0.2. Tuple 2: every margin is met, 0 and 0.
    loss = lazy_quadruplet(q, positives, negatives, other)
    torch.testing.assert_close(loss, torch.tensor((1.25 + 0.0) / 2 + (0.2 + 0.0) / 2))
    torch.testing.assert_close(lazy_quadruplet(q[:1], positives[:1], negatives[:1], other[:1],
                                               margin1=1.0, margin2=0.0), torch.tensor(1.75))


def test_the_lazy_quadruplet_loss_passes_gradcheck():
    g = torch.Generator().manual_seed(0)
    args = [torch.randn(shape, generator=g, dtype=torch.float64, requires_grad=True)
            for shape in ((3, 5), (3, 2, 5), (3, 4, 5), (3, 5))]
    assert lazy_quadruplet(*args).item() > 0
    assert torch.autograd.gradcheck(lazy_quadruplet, args)
