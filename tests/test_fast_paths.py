"""The fast paths of embedding and evaluation give what the plain computations give."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from sklearn.neighbors import KDTree

from vinebench.cli import main
from vinebench.eval.groundtruth import true_matches
from vinebench.eval.ranking import rank
from vinebench.methods.learned import build_for_benchmark


def _tree_matches(db, q, radius):
    origin = db.mean(axis=0)
    found = KDTree(db - origin).query_radius(q - origin, r=radius)
    return [np.sort(f).astype(np.int64) for f in found]


def test_true_matches_are_the_kd_trees_including_scans_exactly_on_the_radius():
    rng = np.random.default_rng(3)
    base = np.array([500_000.0, 4_900_000.0])
    db = base + rng.uniform(0, 60, (300, 2))
    q = base + rng.uniform(0, 60, (40, 2))
    for want, got in zip(_tree_matches(db, q, 5.0), true_matches(db, q, 5.0)):
        np.testing.assert_array_equal(got, want)
        assert got.dtype == np.int64
    # 3-4-5 triangles: a scan 5 m away is a match (inclusive); (3, 4.01) is 5.006 m from the
    # origin, 4.992 m from (6, 8)
    db = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.01], [-3.0, -4.0]])
    got = true_matches(db, np.array([[0.0, 0.0], [6.0, 8.0]]), 5.0)
    assert [g.tolist() for g in got] == [[0, 1, 3], [1, 2]]
    assert true_matches(db, np.zeros((0, 2)), 5.0) == []
    assert [g.tolist() for g in true_matches(np.zeros((0, 2)), np.zeros((2, 2)), 1.0)] == [[], []]


def _perturbed_norms(net: torch.nn.Module) -> None:
    """Running statistics and affine terms far from the identity, so that folding them matters."""
    gen = torch.Generator().manual_seed(7)
    for m in net.modules():
        if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
            c = m.num_features
            m.running_mean.copy_(torch.randn(c, generator=gen) * 0.3)
            m.running_var.copy_(torch.rand(c, generator=gen) + 0.5)
            m.weight.data.copy_(torch.randn(c, generator=gen))  # some negative: max becomes min
            m.bias.data.copy_(torch.randn(c, generator=gen) * 0.1)


@pytest.mark.parametrize("name", ["pointnetvlad", "lpdnet"])
def test_inference_folds_the_norms_into_the_products_without_changing_descriptors(name):
    m = build_for_benchmark(name, device="cpu", points=512)
    _perturbed_norms(m.net)
    m.net.eval()
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(6, 512, 3 if name == "pointnetvlad" else 13, generator=gen) * 2 - 1
    with torch.inference_mode():
        fast = m.net(x)
    with torch.enable_grad():  # gradients on: the plain layers
        plain = m.net(x).detach()
    torch.testing.assert_close(fast, plain, rtol=0, atol=2e-6)
    assert not torch.equal(plain, m.net.train()(x).detach())  # the norms do act here


def test_edges_pooled_a_chunk_of_points_at_a_time_are_the_whole_tensors_bit_for_bit(monkeypatch):
    from vinebench.methods import pointnet_ops as pn

    gen = torch.Generator().manual_seed(4)
    x = torch.randn(2, 300, 8, generator=gen)
    near = torch.randint(0, 300, (2, 300, 5), generator=gen)
    conv, norm = torch.nn.Conv2d(8, 16, (1, 1)), torch.nn.BatchNorm2d(16).eval()
    _perturbed_norms(norm)
    monkeypatch.setattr(pn, "NEIGHBOUR_CHUNK", 128)  # 600 points: four whole chunks and a part
    h = x.reshape(-1, 8)
    with torch.inference_mode():
        whole = pn.max_over_points(conv, norm, pn.gather_neighbours(x, near), dim=2)
        pooled = pn.pooled_edges(lambda part, rows: h.index_select(0, rows.reshape(-1)).view(
            *rows.shape, -1), near, conv, norm)
    assert pooled.shape == (2, 300, 16) and torch.equal(pooled, whole)
    # edges that are the neighbours' features alone: their products once per point, then pooled
    with torch.inference_mode():
        weight, bias = pn.folded(conv.weight.flatten(1), conv.bias, norm)
        once = pn.pooled_neighbours(torch.nn.functional.linear(h, weight), near).add_(bias)
    assert torch.equal(once.relu().view(2, 300, 16), whole)
    # the gather takes each cloud's own points
    assert torch.equal(pn.gather_neighbours(x, near)[1, 7, 2], x[1, near[1, 7, 2]])


def test_feature_space_neighbours_ranked_a_block_of_rows_at_a_time_are_the_whole_matrixs(
        monkeypatch):
    from vinebench.methods import pointnet_ops as pn

    gen = torch.Generator().manual_seed(2)
    points = torch.randn(2, 50, 16, generator=gen)
    want = torch.stack([torch.addmm((p * p).sum(dim=1)[None, :], p, p.T, alpha=-2).topk(
        6, dim=1, largest=False).indices for p in points])
    monkeypatch.setattr(pn, "KNN_ROWS", 7)  # 50 rows: seven whole blocks and a part
    got = pn.knn(points, 6)
    assert torch.equal(got, want) and torch.equal(got[:, :, 0], torch.arange(50).expand(2, 50))


def test_tiny_twin_rankings_are_the_plain_layers_rankings(tiny_twins_cache, monkeypatch):
    from vinebench.bench.embed import pick_rows, read_scans
    from vinebench.synth import default_store

    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    store = default_store("tempo-vine", "tiny", 0)
    clouds = read_scans(store, pick_rows(store.table, "livox", 10, "the tiny twin"))
    for name in ("pointnetvlad", "lpdnet"):
        m = build_for_benchmark(name, device="cpu")
        _perturbed_norms(m.net)
        fast = m.embed(clouds)
        inputs = m.batch(clouds)
        with torch.enable_grad():
            plain = m.net.eval()(inputs).detach().numpy()
        np.testing.assert_allclose(fast, plain, rtol=0, atol=2e-6)
        np.testing.assert_array_equal(rank(fast, fast, "euclidean", 10),
                                      rank(plain, plain, "euclidean", 10))


def _offset_by_offset(x, weight, kmap):
    """A sparse convolution as the plain sum: each offset's products added onto their rows one
    offset after the other (index_add_), a transposed tiling map's rows copied."""
    y = torch.zeros((kmap.n_out, weight.shape[2]))
    if kmap.identity is not None:
        y = x.mm(weight[kmap.identity])
    for k, s, e in kmap.segments:
        y.index_add_(0, kmap.out_index[s:e], x.index_select(0, kmap.in_index[s:e]).mm(weight[k]))
    return y


def test_sparse_networks_give_the_offset_by_offset_descriptors_bit_for_bit(tiny_twins_cache,
                                                                          monkeypatch):
    from vinebench.bench.embed import pick_rows, read_scans
    from vinebench.nn import functional
    from vinebench.synth import default_store

    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    store = default_store("tempo-vine", "tiny", 0)
    clouds = read_scans(store, pick_rows(store.table, "livox", 6, "the tiny twin"))
    for name in ("minkunext_vine", "minkunext", "minkloc3dv2"):
        m = build_for_benchmark(name, device="cpu", batch_size=3)
        fast = m.embed(clouds)
        calls = []
        with monkeypatch.context() as patch:
            patch.setattr(functional, "_forward",
                          lambda *a: calls.append(1) or _offset_by_offset(*a))
            plain = m.embed(clouds)
        assert np.array_equal(fast, plain) and len(calls) > 10, name
        assert np.abs(fast).max() > 0 and len(np.unique(fast[:, 0])) == len(clouds)


def test_fpfh_input_step_then_descriptor_is_its_embedding(zone_store):
    from vinebench.bench.embed import pick_rows, read_scans
    from vinebench.data.store import DatasetStore
    from vinebench.registry import build_method

    store = DatasetStore.open(zone_store)
    clouds = read_scans(store, pick_rows(store.table, "livox", 4, "the store"))
    m = build_method("fpfh")
    inputs = [m.network_input(c) for c in clouds]
    np.testing.assert_array_equal(m.embed_inputs(inputs), m.embed(clouds))
    assert m.network_input(clouds[0][:5]) is None
    # its library part is the Open3D features whose normalised means are the descriptors
    features = m.library_part(inputs + [None])
    assert len(features) == 4 and features[0].shape == (33, len(inputs[0]))
    means = np.stack([f.mean(axis=1) for f in features])
    norms = np.linalg.norm(means, axis=1, keepdims=True)
    assert (norms > 0).any()
    np.testing.assert_allclose(m.embed_inputs(inputs),
                               np.where(norms > 0, means / np.where(norms > 0, norms, 1), 0),
                               rtol=1e-6)


def test_bench_embed_records_a_networks_products_with_their_shapes_and_layouts():
    from vinebench.bench.embed import products_seconds, recorded_products

    class Net:
        net = None

        def embed_inputs(self, inputs):
            x = torch.stack(inputs)                              # (2, 5, 3)
            w = torch.ones(4, 3)
            with torch.inference_mode():
                y = torch.nn.functional.linear(x, w)              # (2, 5, 4), one linear
                z = torch.mm(y.reshape(10, 4), w.T.contiguous().T)  # a strided operand
                return (z.relu() + 1).sum()

    calls = recorded_products(Net(), [torch.rand(5, 3), torch.rand(5, 3)])
    assert [c[0].overloadpacket.__name__ for c in calls] == ["linear", "mm"]
    (_, x_shape, x_stride, *_), (_, w_shape, *_) = calls[0][1]
    assert x_shape == (2, 5, 3) and x_stride == (15, 3, 1) and w_shape == (4, 3)
    assert calls[1][1][1][1:3] == ((4, 3), (1, 4))  # the transposed (3, 4) weight's layout
    assert products_seconds(calls) > 0 and products_seconds([]) == 0


def test_bench_embed_counts_lpdnets_neighbour_searches_and_selections(monkeypatch):
    from vinebench.bench.embed import SELECTIONS, recorded_products
    from vinebench.methods import lpd_features, pointnet_ops

    m = build_for_benchmark("lpdnet", device="cpu", points=256)
    rng = np.random.default_rng(3)
    clouds = [rng.uniform(-30, 30, (n, 4)).astype(np.float32) for n in (5000, 150)]
    inputs = [m.network_input(c) for c in clouds]
    # the feature-space graph's top-20 of each block of ranked rows, the KD-tree's searches aside
    calls = recorded_products(m, inputs, SELECTIONS)
    assert [c[0].overloadpacket.__name__ for c in calls] == ["topk", "topk"]
    assert [c[1][0][1] for c in calls] == [(256, 256), (256, 256)] and calls[0][1][1] == 20
    searched = []
    for module, name in ((lpd_features, "neighbours"), (pointnet_ops, "kd_tree_knn")):
        real = getattr(module, name)
        monkeypatch.setattr(module, name, lambda points, k, *a, real=real, name=name: (
            searched.append((name, tuple(points.shape), k)), real(points, k, *a))[1])
    m.library_part(inputs)
    # the local features' 100 nearest among the distinct points (150 of the second cloud's 256
    # padded ones), the cartesian graph's 20 nearest among all
    assert searched == [("neighbours", (256, 3), 100), ("kd_tree_knn", (1, 256, 3), 20),
                        ("neighbours", (150, 3), 100), ("kd_tree_knn", (1, 256, 3), 20)]


def test_bench_evaluation_times_the_whole_evaluation_against_the_searches(tmp_path, zone_store):
    out = tmp_path / "evaluation.json"
    assert main(["bench", "evaluation", "--protocol", "tempo_livox_zones", "--data",
                 str(zone_store), "--dim", "16", "--nested", "8,16", "--repeats", "2",
                 "--output", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["pairs"] > 0 and row["sizes"] == 2
    assert row["search_s"] > 0 and row["ratio"] == row["evaluate_s"] / row["search_s"]
    assert row["vineyard_ratio"] == row["evaluate_s"] / row["recalls_s"]


def test_bench_evaluation_refuses_sizes_that_do_not_rise_to_the_dimension(zone_store, capsys):
    assert main(["bench", "evaluation", "--protocol", "tempo_livox_zones", "--data",
                 str(zone_store), "--dim", "16", "--nested", "8,12"]) != 0
    assert "must rise to --dim 16" in capsys.readouterr().err
    assert main(["bench", "evaluation", "--data", str(zone_store), "--repeats", "0"]) != 0
    assert "--repeats 0" in capsys.readouterr().err


def test_bench_embed_refuses_a_sensor_the_store_lacks(zone_store, capsys):
    assert main(["bench", "embed", "--method", "random", "--data", str(zone_store),
                 "--sensor", "velodyne"]) != 0
    assert "no scans of sensor 'velodyne'" in capsys.readouterr().err


def test_pair_metrics_first_hits_are_the_plain_loops_for_unsorted_lists_and_empty_queries():
    from vinebench.eval.metrics import MISS, pair_metrics

    rng = np.random.default_rng(4)
    n_db, k = 60, 25
    ranked = np.stack([rng.permutation(n_db)[:k] for _ in range(30)])
    matches = [list(rng.permutation(n_db)[:rng.integers(0, 4)]) for _ in range(30)]  # unsorted
    want = []
    for r, m in zip(ranked, matches):
        if m:
            hit = [j for j, d in enumerate(r) if d in m]
            want.append(hit[0] if hit else MISS)
    got = pair_metrics("p", ranked, matches, n_db)
    assert got.first_hit == want and got.queries_skipped == sum(not m for m in matches)
    assert MISS in want and any(w >= 0 for w in want)
