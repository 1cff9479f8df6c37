"""The Minkowski-family methods: entries, parameter counts, checkpoints, embedding."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from perturbed import load_perturbed

from vinebench.errors import VinebenchError
from vinebench.hashing import file_hash
from vinebench.methods import minkowski
from vinebench.methods.minkowski_nets import build_network, count_parameters
from vinebench.registry import build_method, resolve_method

EXACT = {"minkunext": 43_477_473, "minkunext_vine": 27_855_841}


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def networks():
    torch.manual_seed(0)
    return {name: build_network(name, resolve_method(name).config)
            for name in ("minkunext", "minkunext_vine", "minkloc3dv2")}


def clouds(n: int, points: int = 400, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        r = rng.uniform(2, 40, points)
        a = rng.uniform(0, 2 * np.pi, points)
        z = rng.uniform(-1.5, 2.5, points)
        out.append(np.c_[r * np.cos(a), r * np.sin(a), z, rng.uniform(0, 1, points)].astype(np.float32))
    return out


def trained(name: str, seed: int = 1) -> minkowski.SparseNetMethod:
    """A method whose weights are 'loaded' from a random state dict (with sane BN statistics)."""
    return load_perturbed(minkowski.build(name, device="cpu"), seed)


def test_parameter_counts_are_the_seed_networks(networks):
    for name, count in EXACT.items():
        assert count_parameters(networks[name]) == count
        assert resolve_method(name).entry.meta.params == count
    n = count_parameters(networks["minkloc3dv2"])
    assert abs(n - 2_663_567) <= 0.001 * 2_663_567
    assert resolve_method("minkloc3dv2").entry.meta.params == n


def test_metadata_of_the_entries():
    vine = resolve_method("minkunext_vine").entry.meta
    assert (vine.dim, vine.nested_dims, vine.similarity, vine.learned) == (192, (64, 128, 192),
                                                                          "euclidean", True)
    assert resolve_method("minkunext").entry.meta.dim == 512
    assert resolve_method("minkloc3dv2").entry.meta.dim == 256
    for name in ("minkunext", "minkunext_vine", "minkloc3dv2"):
        assert resolve_method(name).entry.defaults["device"] == "auto"


def test_parameter_names_and_shapes_follow_the_seed(networks):
    vine = networks["minkunext_vine"].state_dict()
    assert vine["conv0p1s1.kernel"].shape == (125, 1, 32)
    assert vine["conv1p1s2.kernel"].shape == (8, 32, 32)
    assert vine["block1.0.conv.kernel"].shape == (32, 32)          # 1x1x1: a plain matrix, as ME
    assert vine["block1.0.pwconv1.kernel"].shape == (27, 32, 128)
    assert vine["block2.0.downsample.0.kernel"].shape == (32, 64)
    assert "block2.0.downsample.1.bn.running_mean" in vine
    assert vine["block5.0.conv.kernel"].shape == (320, 192)
    assert vine["convtr5p8s2.kernel"].shape == (8, 192, 192)
    assert vine["GeM_pool.p"].tolist() == [3.0]
    full = networks["minkunext"].state_dict()
    assert full["final.kernel"].shape == (128, 512) and full["final.bias"].shape == (1, 512)
    assert "convtr7p2s2.kernel" in full and "block8.0.conv.kernel" in full  # built, unused
    loc = networks["minkloc3dv2"].state_dict()
    assert loc["backbone.conv0.kernel"].shape == (125, 1, 64)
    assert loc["backbone.blocks.1.0.eca.conv.weight"].shape == (1, 1, 5)
    assert loc["backbone.blocks.3.0.eca.conv.weight"].shape == (1, 1, 3)
    assert loc["backbone.conv1x1.2.kernel"].shape == (128, 256)
    assert loc["backbone.tconvs.1.kernel"].shape == (8, 256, 256)
    assert "pooling.pooling.p" in loc


def test_listing_methods_does_not_import_torch():
    code = ("import sys\n"
            "from vinebench.commands.listing import method_rows\n"
            "from vinebench.registry import resolve_method\n"
            "for n in ('minkunext', 'minkunext_vine', 'minkloc3dv2'): resolve_method(n).entry\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_embed_refuses_to_run_without_trained_weights():
    m = build_method("minkloc3dv2", device="cpu")
    assert m.weights_hash is None and m.config["device"] == "cpu"
    with pytest.raises(VinebenchError, match="has no trained weights: pass --weights PATH"):
        m.embed(clouds(1))


def test_checkpoint_round_trip_in_every_accepted_layout(tmp_path):
    src = trained("minkloc3dv2")
    want = src.embed(clouds(2))
    state = src.state_dict()
    layouts = {"raw.pth": state, "model.pth": {"model": state, "epoch": 3},
               "sd.pth": {"state_dict": state},
               "dp.pth": {f"module.{k}": v for k, v in state.items()}}
    for fname, obj in layouts.items():
        path = tmp_path / fname
        torch.save(obj, path)
        m = build_method("minkloc3dv2", device="cpu")
        m.load_weights(path)
        assert m.weights_hash == file_hash(path)
        np.testing.assert_array_equal(m.embed(clouds(2)), want)


def test_a_checkpoint_that_does_not_fit_names_the_first_mismatch(tmp_path):
    state = trained("minkloc3dv2").state_dict()
    m = build_method("minkloc3dv2", device="cpu")
    cases = {
        "missing.pth": ({k: v for k, v in state.items() if k != "backbone.bn0.bn.weight"},
                        "missing parameter 'backbone.bn0.bn.weight'"),
        "extra.pth": ({**state, "backbone.head.weight": torch.zeros(2)},
                      "unexpected parameter 'backbone.head.weight'"),
        "shape.pth": ({**state, "backbone.conv0.kernel": torch.zeros(27, 1, 64)},
                      r"parameter 'backbone.conv0.kernel' has shape \(27, 1, 64\) in the checkpoint, "
                      r"\(125, 1, 64\) in the network"),
    }
    for fname, (obj, message) in cases.items():
        path = tmp_path / fname
        torch.save(obj, path)
        with pytest.raises(VinebenchError, match=message) as info:
            m.load_weights(path)
        assert str(path) in str(info.value) and "\n" not in str(info.value)
        assert m.weights_hash is None  # nothing was loaded
    other = tmp_path / "vine.pth"
    torch.save(trained("minkunext_vine").state_dict(), other)
    with pytest.raises(VinebenchError, match="does not fit minkloc3dv2: missing parameter"):
        m.load_weights(other)
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(VinebenchError, match="is not a PyTorch checkpoint"):
        m.load_weights(junk)
    with pytest.raises(VinebenchError, match="does not exist"):
        m.load_weights(tmp_path / "absent.pth")


def test_embedding_is_deterministic_batched_and_reports_progress():
    m = trained("minkunext_vine")
    data = clouds(5, points=250, seed=3)
    seen = []
    a = m.embed(data, progress=seen.append)
    assert a.shape == (5, 192) and a.dtype == np.float32 and np.isfinite(a).all()
    assert sum(seen) == 5 and len(seen) == 1  # one batch of 8 covers all five
    b = m.embed(data)
    np.testing.assert_array_equal(a, b)
    again = minkowski.build("minkunext_vine", device="cpu")
    again.load_state_dict(m.state_dict())
    np.testing.assert_array_equal(again.embed(data), a)
    one_by_one = np.concatenate([m.embed([c]) for c in data])
    np.testing.assert_allclose(one_by_one, a, rtol=1e-4, atol=1e-5)  # batch items do not mix
    small = minkowski.build("minkunext_vine", device="cpu", batch_size=2)
    small.load_state_dict(m.state_dict())
    steps = []
    np.testing.assert_allclose(small.embed(data, progress=steps.append), a, rtol=1e-4, atol=1e-5)
    assert steps == [2, 2, 1]


def test_an_empty_cloud_gets_a_zero_descriptor():
    m = trained("minkloc3dv2")
    empty = np.zeros((3, 4), dtype=np.float32)  # every point has a zero coordinate
    out = m.embed([clouds(1)[0], empty])
    assert np.abs(out[0]).sum() > 0 and not out[1].any()


def test_minkunext_embeds_512_dimensions():
    m = trained("minkunext")
    out = m.embed(clouds(2, points=300))
    assert out.shape == (2, 512) and np.isfinite(out).all()


def test_device_and_settings_are_checked():
    with pytest.raises(VinebenchError, match="unknown device"):
        build_method("minkloc3dv2", device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(VinebenchError, match="sees no CUDA GPU"):
            build_method("minkloc3dv2", device="cuda")
    with pytest.raises(VinebenchError, match="batch_size"):
        build_method("minkloc3dv2", device="cpu", batch_size=0)
    raw = build_method("minkunext_vine+raw", device="cpu")
    assert raw.config["normalise"] is False
