"""The 4,096-point input of the point-based networks: count, range, determinism, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from vinebench.errors import DataError
from vinebench.methods.pointsample import (MIN_POINTS, PointSampling, occupied, voxel_centroids,
                                           voxel_size_for)


def scan(points: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = 50.0 * np.sqrt(rng.uniform(0.001, 1.0, points))
    a = rng.uniform(0, 2 * np.pi, points)
    z = rng.uniform(-2.0, 3.0, points)
    return np.c_[r * np.cos(a), r * np.sin(a), z, rng.uniform(0, 1, points)].astype(np.float32)


def test_a_large_scan_gives_4096_distinct_points_centred_in_the_unit_cube():
    out = PointSampling()(scan(20_000))
    assert out.shape == (4096, 3) and out.dtype == np.float32
    assert np.abs(out).max() == pytest.approx(1.0) and np.abs(out).max() <= 1.0
    np.testing.assert_allclose(out.mean(axis=0), 0.0, atol=1e-6)
    assert len(np.unique(out, axis=0)) == 4096  # voxel centroids: no point twice


def test_the_voxel_search_lands_just_above_the_target():
    xyz = scan(20_000)[:, :3].astype(np.float64)
    size = voxel_size_for(xyz, 4096)
    assert 4096 <= occupied(xyz, size) <= 4096 * 1.02
    assert len(voxel_centroids(xyz, size)) == occupied(xyz, size)
    assert occupied(xyz, size * 1.1) < occupied(xyz, size)


def test_the_same_cloud_gives_the_same_points_and_the_seed_changes_the_pick():
    cloud = scan(12_000, seed=3)
    a, b = PointSampling()(cloud), PointSampling()(cloud.copy())
    np.testing.assert_array_equal(a, b)
    shuffled = cloud[np.random.default_rng(0).permutation(len(cloud))]
    np.testing.assert_allclose(PointSampling()(shuffled), a, atol=1e-6)  # centroids, in key order
    assert not np.array_equal(PointSampling(seed=1)(cloud), a)
    drawn = PointSampling()(cloud, rng=np.random.default_rng(7))
    assert drawn.shape == a.shape and not np.array_equal(drawn, a)


def test_a_small_cloud_is_padded_with_repeats_of_its_own_points():
    cloud = scan(500, seed=1)
    out = PointSampling()(cloud)
    assert out.shape == (4096, 3)
    assert len(np.unique(out, axis=0)) == 500
    # every original point is there, up to the common centring and scale
    xyz = cloud[:, :3].astype(np.float64)
    padded = np.concatenate([xyz, xyz[np.sort(np.random.default_rng(0).choice(500, 3596))]])
    expected = (padded - padded.mean(0)) / np.abs(padded - padded.mean(0)).max()
    np.testing.assert_allclose(out, expected, atol=1e-6)


def test_the_zero_and_range_filters_apply_before_the_pick():
    cloud = scan(300, seed=2)
    far = np.array([[90.0, 0.0, 1.0, 0.5]], dtype=np.float32)
    zero = np.array([[0.0, 5.0, 1.0, 0.5]], dtype=np.float32)
    with_outliers = np.concatenate([cloud, far, zero])
    np.testing.assert_array_equal(PointSampling(points=256)(with_outliers),
                                  PointSampling(points=256)(cloud))
    kept = PointSampling(points=256, max_range=None, drop_zero=False).filtered(with_outliers)
    assert len(kept) == 302


def test_nan_tiny_and_degenerate_clouds_are_refused_in_one_line():
    nan = scan(1000)
    nan[5, 1] = np.nan
    cases = [
        (nan, r"1 of 1000 points with a NaN or infinite coordinate"),
        (scan(MIN_POINTS - 1), r"has 9 usable points \(no zero coordinate, within 60 m\) of 9; at "
                               r"least 10 are needed"),
        (np.r_[scan(5), np.zeros((50, 4), np.float32)], r"has 5 usable points"),
        (np.tile([[1.0, 2.0, 3.0]], (40, 1)), r"all 4096 points of the cloud coincide"),
        (np.zeros((5,)), r"must be an \(N, 3\+\) array"),
    ]
    for cloud, message in cases:
        with pytest.raises(DataError, match=message) as info:
            PointSampling()(cloud)
        assert "\n" not in str(info.value)


def test_settings_are_checked_and_round_trip_through_a_config():
    s = PointSampling(points=1024, max_range=30.0, seed=5)
    assert PointSampling.from_config({**s.as_config(), "device": "cpu"}) == s
    for bad in ({"points": 0}, {"max_range": -1.0}, {"seed": 1.5}):
        with pytest.raises(DataError):
            PointSampling(**bad)
