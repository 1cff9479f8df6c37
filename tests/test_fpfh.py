import subprocess
import sys

import numpy as np
import pytest

from vinebench.registry import build_method

o3d = pytest.importorskip("open3d")


def plane(seed: int, n: int = 2000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy, z, intensity = rng.uniform(-3, 3, (n, 2)), rng.normal(0, 0.01, n), rng.uniform(0, 1, n)
    return np.c_[xy, z, intensity].astype(np.float32)


def sphere(seed: int, n: int = 2000, radius: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v *= radius / np.linalg.norm(v, axis=1, keepdims=True)
    return (v + rng.normal(0, 0.01, (n, 3))).astype(np.float32)


@pytest.fixture(scope="module")
def method():
    return build_method("fpfh")


def test_descriptor_is_a_unit_33_vector(method):
    assert method.meta.dim == 33 and method.meta.similarity == "cosine"
    calls: list[int] = []
    out = method.embed([plane(0), sphere(1)], progress=calls.append)
    assert out.shape == (2, 33) and out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-6)
    assert (out >= 0).all()
    assert calls == [1, 1]


def test_deterministic_and_independent_of_point_order(method):
    cloud = sphere(2, n=6000)  # about 2 points per voxel, so the voxel means are real averages
    first = method.embed([cloud])
    np.testing.assert_array_equal(first, method.embed([cloud]))
    shuffled = cloud[np.random.default_rng(3).permutation(len(cloud))]
    # Only the order of the sums inside each voxel changes; Open3D's result is otherwise order-free.
    np.testing.assert_allclose(method.embed([shuffled]), first, rtol=0, atol=1e-6)


def test_shapes_are_told_apart(method):
    p1, p2, s1, s2 = method.embed([plane(4), plane(5), sphere(6), sphere(7)])
    assert p1 @ p2 > 0.99 and s1 @ s2 > 0.99
    assert p1 @ s1 < 0.95
    assert 1 - p1 @ s1 > 5 * max(1 - p1 @ p2, 1 - s1 @ s2)


def test_degenerate_clouds_give_zeros(method):
    grid = np.stack(np.meshgrid(np.arange(3), np.arange(3)), axis=-1).reshape(-1, 2) * 0.3
    few = np.c_[grid, 0.01 * np.arange(9)].astype(np.float32)  # 9 points, 0.3 m apart: too few
    one_voxel = np.random.default_rng(9).uniform(0, 0.05, (50, 3)).astype(np.float32)
    isolated = np.arange(20, dtype=np.float32)[:, None] * np.array([5.0, 0.0, 0.0], np.float32)
    empty = np.zeros((0, 4), np.float32)
    out = method.embed([few, one_voxel, isolated, empty, plane(10)])
    assert not out[:4].any()
    assert np.linalg.norm(out[4]) == pytest.approx(1.0, abs=1e-6)
    # The same 9 points pass a lower bar; the 20 isolated ones have features, but all zero.
    assert np.linalg.norm(build_method("fpfh", min_points=5).embed([few])) == pytest.approx(1.0, abs=1e-6)


def test_thread_limit_is_restored(method):
    before = o3d.utility.get_max_threads()
    build_method("fpfh", threads=1).embed([plane(11, n=200)])
    assert o3d.utility.get_max_threads() == before


def test_modules_import_without_open3d_or_torch():
    code = ("import sys, vinebench.methods.fpfh, vinebench.methods.scan_context; "
            "print('open3d' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
