"""Preprocessing of the Minkowski-family methods on hand-made clouds (docs/reference.md section 1)."""

from __future__ import annotations

import numpy as np
import pytest

from vinebench.errors import DataError
from vinebench.preprocess import Preprocessing, voxelise


def test_points_with_any_zero_coordinate_are_dropped_but_zero_intensity_is_kept():
    cloud = np.array([[1.0, 2.0, 3.0, 0.0],    # intensity 0: kept
                      [0.0, 2.0, 3.0, 9.0],    # x == 0: dropped
                      [1.0, 0.0, 3.0, 9.0],    # y == 0: dropped
                      [1.0, 2.0, 0.0, 9.0],    # z == 0: dropped
                      [-1.0, -2.0, -3.0, 9.0]], dtype=np.float32)
    kept = Preprocessing().filter(cloud)
    np.testing.assert_array_equal(kept, [[1, 2, 3], [-1, -2, -3]])
    assert len(Preprocessing(drop_zero=False).filter(cloud)) == 5


def test_horizontal_range_is_strictly_below_60_m_and_ignores_z():
    cloud = np.array([[60.0, 1e-3, 1.0],      # range just over 60: dropped
                      [59.99, 0.5, 1.0],      # kept
                      [36.0, 48.0, 1.0],      # exactly 60 (36-48-60): dropped
                      [30.0, 40.0, 500.0],    # range 50, far up: kept
                      [-42.0, -42.0, 1.0]])   # range 59.4: kept
    kept = Preprocessing().filter(cloud)
    np.testing.assert_allclose(kept[:, :2], [[59.99, 0.5], [30.0, 40.0], [-42.0, -42.0]])
    assert len(Preprocessing(max_range=None).filter(cloud)) == 5
    np.testing.assert_allclose(Preprocessing(max_range=55.0).filter(cloud)[:, :2], [[30.0, 40.0]])


def test_normalisation_subtracts_the_centroid_then_divides_by_the_scale():
    xyz = np.array([[1.0, 2.0, 3.0], [3.0, 6.0, -3.0]])
    pre = Preprocessing()
    np.testing.assert_allclose(pre.normalised(xyz), [[-1 / 60, -2 / 60, 3 / 60],
                                                     [1 / 60, 2 / 60, -3 / 60]])
    np.testing.assert_allclose(Preprocessing(scale=2.0).normalised(xyz), [[-0.5, -1, 1.5],
                                                                          [0.5, 1, -1.5]])
    np.testing.assert_array_equal(Preprocessing(normalise=False).normalised(xyz), xyz)


def test_quantisation_floors_negative_values_and_keeps_unique_voxels():
    pre = Preprocessing(quantization_size=0.5)
    pts = np.array([[0.1, 0.2, 0.3], [0.4, 0.1, 0.2],     # same voxel (0, 0, 0)
                    [-0.1, 0.0, 0.0],                     # floor(-0.2) = -1
                    [1.0, -1.0, 2.49]])
    np.testing.assert_array_equal(pre.quantise(pts), [[-1, 0, 0], [0, 0, 0], [2, -2, 4]])
    assert pre.quantise(pts).dtype == np.int32
    assert pre.quantise(np.empty((0, 3))).shape == (0, 3)


def test_the_full_pipeline_on_a_hand_cloud():
    # Centroid (10, 20, 2); after /60 and 0.01 voxels the offsets below land on known voxels.
    cloud = np.array([[10.0 + 0.9, 20.0, 2.0 + 1.5],
                      [10.0 - 0.9, 20.0, 2.0 - 1.5],
                      [10.0, 20.0 + 6.0, 2.0],
                      [10.0, 20.0 - 6.0, 2.0],
                      [0.0, 5.0, 5.0],           # dropped (x == 0): not in the centroid
                      [70.0, 0.5, 1.0]],         # dropped (range >= 60)
                     dtype=np.float32)
    vox = voxelise(cloud)
    # 0.9 / 60 / 0.01 = 1.5 -> 1 and -2; 1.5 / 60 / 0.01 = 2.5 -> 2 and -3; 6 / 60 / 0.01 = 10
    np.testing.assert_array_equal(vox, [[-2, 0, -3], [0, -10, 0], [0, 10, 0], [1, 0, 2]])
    raw = voxelise(cloud, {"normalise": False, "quantization_size": 1.0})
    np.testing.assert_array_equal(raw, [[9, 20, 0], [10, 14, 2], [10, 20, 3], [10, 26, 2]])


def test_settings_come_from_a_method_config_and_bad_ones_are_refused():
    pre = Preprocessing.from_config({"normalise": False, "quantization_size": 0.05, "device": "cpu"})
    assert (pre.normalise, pre.quantization_size, pre.max_range) == (False, 0.05, 60.0)
    with pytest.raises(DataError, match="quantization_size"):
        Preprocessing(quantization_size=0)
    with pytest.raises(DataError, match="max_range"):
        Preprocessing(max_range=-1.0)
    with pytest.raises(DataError, match=r"\(N, 3\+\)"):
        Preprocessing()(np.zeros((4, 2)))


def test_non_finite_points_are_dropped():
    cloud = np.array([[1.0, 1.0, 1.0], [np.nan, 1.0, 1.0], [np.inf, 2.0, 2.0]], dtype=np.float32)
    assert len(Preprocessing().filter(cloud)) == 1
