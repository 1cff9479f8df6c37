"""`vinebench data realism`: scan statistics on hand-made clouds and stores, gap fractions on
hand-made scenes, the refusal of a foreign generator version, and the command on a tiny twin."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import make_store
from vinebench.cli import main
from vinebench.realism import statistics as R
from vinebench.errors import DataError


def _cloud(xyz) -> np.ndarray:
    xyz = np.asarray(xyz, np.float32)
    return np.c_[xyz, np.ones(len(xyz), np.float32)]


# ---------------------------------------------------------------------------------- scan statistics

def test_far_off_axis_bins_of_the_scan_context_grid():
    grid = R.GridSpec.of_method()
    assert (grid.rings, grid.sectors, grid.max_range) == (20, 60, 60.0)
    far = R.far_off_axis_bins(grid)
    # rings 1..19 (inner edge 3 m and more); sectors 2..27 and 32..57 (12-168 and 192-348 degrees)
    assert far.sum() == 19 * 52
    assert not far[0].any() and far[1:].all(axis=0).sum() == 52
    assert np.flatnonzero(far[1]).tolist() == list(range(2, 28)) + list(range(32, 58))


def test_cloud_stats_count_what_the_hand_counts():
    grid = R.GridSpec.of_method()
    far = R.far_off_axis_bins(grid)
    cloud = _cloud([[1, 0, 0],        # 1 m ahead: ring 0
                    [0, 15, 0],       # |y| 15: ring 5, sector 15 (far, off axis)
                    [20, 1, 0],       # 20.02 m, 2.9 degrees: on the axis
                    [-5, -12, 0],     # |y| 12, 13 m, 247 degrees: far, off axis
                    [0, 0, 0],        # a driver's "no return"
                    [np.nan, 1, 1]])  # not finite
    s = R.cloud_stats(cloud, grid, far)
    assert s.returns == 4 and s.lateral == 2 and s.far_off_axis == 2
    assert s.range_counts.tolist() == [1, 0, 0, 2, 1, 0, 0]
    assert s.bins_non_empty == 4 and s.far_bins_non_empty == 2
    g = R.group_stats([s, s], far)
    assert g["lateral_10m_share"] == 0.5 and g["far_off_axis_share"] == 0.5
    assert g["bins_non_empty"] == round(4 / 1200, 4)
    assert g["far_off_axis_bins_non_empty"] == round(2 / 988, 4)
    assert g["range_histogram"] == {"0-2": 0.25, "2-5": 0.0, "5-10": 0.0, "10-20": 0.5,
                                    "20-40": 0.25, "40-80": 0.0, ">80": 0.0}


def test_headings_and_the_along_row_test():
    e = np.array([0.0, 0.0, 0.0, 3.0, 6.0])
    n = np.array([0.0, 3.0, 6.0, 6.0, 6.0])
    h = R.run_headings(e, n)
    assert np.allclose(h[[0, 1, 3, 4]], [0.0, 0.0, 90.0, 90.0]) and np.isclose(h[2], 45.0)
    assert R.along_axis(np.array([0.0, 180.0, 171.0, 9.0, 11.0, 90.0]), 0.0).tolist() == \
        [True, True, True, True, False, False]


def _run_store(tmp_path, k_lateral: list[int], n: int = 100):
    """One run north along a row, then east along the headland; scan i holds k_lateral[i] of its
    n points at |y| = 12 m, the rest 1 m ahead."""
    xy = np.array([[400000.0, 5000000.0 + 4 * i] for i in range(6)]
                  + [[400000.0 + 4 * i, 5000024.0] for i in range(1, 4)])
    clouds = []
    for k in k_lateral:
        pts = np.zeros((n, 3))
        pts[:, 0] = 1.0
        pts[:k, 1] = 12.0
        pts[:k, 0] = np.arange(k)  # distinct points, not one voxel
        clouds.append(_cloud(pts))
    return make_store(tmp_path / "store", {("2024-06-10", "run1"): xy},
                      {("2024-06-10", "run1"): clouds})


def test_scan_statistics_select_along_row_scans_and_pool_returns(tmp_path):
    from vinebench.data.store import DatasetStore

    # six scans along the row (k = 0..5 lateral points), then three heading east (k = 50)
    store = DatasetStore.open(_run_store(tmp_path, [0, 1, 2, 3, 4, 5, 50, 50, 50]))
    along = R.scan_statistics(store, row_bearing=0.0)
    assert len(along) == 1
    g = along[0]
    # the last row scan's heading (from its neighbours) is 27 degrees: five scans pass
    assert (g["scans"], g["scans_selected"], g["scans_measured"]) == (9, 5, 5)
    assert g["selection"] == "along_row" and g["month"] == 6 and g["section"] == "trellis"
    assert g["lateral_10m_share"] == round((0 + 1 + 2 + 3 + 4) / 500, 4)
    every = R.scan_statistics(store, row_bearing=None)[0]
    assert every["scans_selected"] == 9 and every["selection"] == "all"
    assert every["lateral_10m_share"] == round((15 + 150) / 900, 4)
    assert every["returns_per_scan"] == {"median": 100.0, "p10": 100.0, "p90": 100.0}
    # every 2nd scan of the run, in time order: k = 0, 2, 4
    second = R.scan_statistics(store, row_bearing=0.0, every=2)[0]
    assert second["scans_measured"] == 3 and second["lateral_10m_share"] == round(6 / 300, 4)
    capped = R.scan_statistics(store, row_bearing=None, max_scans=2)[0]
    assert capped["scans_measured"] == 2  # the first and the last: k = 0 and 50
    assert capped["lateral_10m_share"] == 0.25


def test_only_the_first_campaign_of_a_month_is_measured(tmp_path):
    from vinebench.data.store import DatasetStore

    line = np.c_[np.full(3, 400000.0), 5000000.0 + 4 * np.arange(3)]
    root = make_store(tmp_path / "s", {("2024-06-20", "run1"): line, ("2024-06-05", "run1"): line,
                                       ("2024-07-01", "run1"): line})
    groups = R.scan_statistics(DatasetStore.open(root))
    assert [(g["month"], g["campaign"]) for g in groups] == [(6, "2024-06-05"), (7, "2024-07-01")]


# ------------------------------------------------------------------------------------ gap fractions

def _flat_block(rows: int = 10, spacing: float = 2.0, kind: str = "trellis"):
    from vinebench.synth.layout import Block, Terrain

    terrain = Terrain(-20.0, -80.0, 1.0, np.zeros((161, 61)))
    x = spacing * np.arange(rows) - spacing * (rows // 2)
    return terrain, Block(kind, x, np.full(rows, -50.0), np.full(rows, 50.0), 5.0, 1.0)


def _scene(add):
    from vinebench.synth import geometry as g

    ms = g.MeshSet()
    add(ms, g)
    return g.Scene(ms, nthreads=1)


def test_opaque_walls_block_below_their_top_and_nothing_above():
    from vinebench.synth.realism import wall_gap_fractions

    terrain, block = _flat_block()
    # a 1 m high, 0.2 m thick opaque wall along every row
    centres = np.c_[block.x, np.zeros(10), np.full(10, 0.5)]
    scene = _scene(lambda ms, g: ms.add("wood", g.boxes(centres, [0.1, 60.0, 0.5])))
    got = wall_gap_fractions(scene, terrain, block, (0.2, 0.42, 0.9, 1.1, 1.8))
    assert got["corridors"] == [3, 4, 5]  # three inter-rows on either side of each inside the block
    assert got["through_1_wall"] == [0.0, 0.0, 0.0, 1.0, 1.0]
    assert got["through_3_walls"] == [0.0, 0.0, 0.0, 1.0, 1.0]
    # 90 m of row kept (5 m from each end) every 0.1 m, both ways, from three inter-rows
    assert got["rays_per_height"]["through_1_wall"] == 3 * 2 * 900


def test_a_wall_of_slats_passes_its_hole_share():
    from vinebench.synth.realism import wall_gap_fractions

    terrain, block = _flat_block()
    # slats 0.1 m wide every 0.4 m along each row: a quarter of the wall is wood, aligned row to row
    ys = np.arange(-60.0, 60.0, 0.4) + 0.2
    cx = np.repeat(block.x, len(ys))
    cy = np.tile(ys, len(block.x))
    scene = _scene(lambda ms, g: ms.add("wood", g.boxes(np.c_[cx, cy, np.full(len(cx), 1.0)],
                                                       [0.05, 0.05, 1.0])))
    got = wall_gap_fractions(scene, terrain, block, (0.5, 2.5), step=0.013)
    assert got["through_1_wall"][0] == pytest.approx(0.75, abs=0.005)
    assert got["through_3_walls"][0] == pytest.approx(0.75, abs=0.005)
    assert got["through_1_wall"][1] == 1.0


def test_pergola_roof_gap_fraction_is_the_uncovered_share():
    from vinebench.synth.realism import roof_gap_fraction

    terrain, block = _flat_block(rows=3, spacing=3.5, kind="pergola")
    # a roof at 2.2 m over the western half of each inter-row
    half = 3.5 / 4
    centres = np.c_[block.x[:-1] + half, np.zeros(2), np.full(2, 2.2)]
    scene = _scene(lambda ms, g: ms.add("leaf", g.quads(centres, np.tile([half, 0, 0], (2, 1)),
                                                        np.tile([0, 60.0, 0], (2, 1)))))
    got = roof_gap_fraction(scene, terrain, block)
    # 12 rays across each inter-row (0.3 m clear of the rows, 0.25 m apart), 6 under the roof
    assert got["gap_fraction"] == 0.5 and got["rays"] == 2 * 12 * 360


def test_ray_heights_hold_the_sensor_mounts():
    from vinebench.synth.realism import ray_heights

    h = ray_heights()
    assert h[0] == 0.2 and h[-1] == 2.0 and {0.42, 0.8, 1.0} <= set(h) and len(h) == 20


def test_a_foreign_generator_version_is_refused(tmp_path, capsys):
    from vinebench.data.store_write import update_meta
    from vinebench.synth.build import GENERATOR_VERSION
    from vinebench.synth.realism import check_twin

    line = np.c_[np.full(3, 400000.0), 5000000.0 + 4 * np.arange(3)]
    root = make_store(tmp_path / "s", {("2023-06-06", "run1"): line})
    with pytest.raises(DataError, match="not a synthetic twin"):
        check_twin({"synthetic": False}, root)
    old = GENERATOR_VERSION + 7
    update_meta(root, lambda m: {**m, "synthetic": True, "source": {
        "generator": "vinebench.synth", "version": old, "dataset": "tempo-vine", "seed": 0}})
    assert main(["data", "realism", str(root), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"version {old}" in err and "--scans-only" in err
    # the scan statistics alone still work
    assert main(["data", "realism", str(root), "--scans-only", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["stores"][0]
    assert doc["scene_measured"] is False and doc["months"][0]["scans"][0]["scans"] == 3


def test_store_or_preset_exactly_one(capsys, tmp_path):
    assert main(["data", "realism"]) == 2
    assert "exactly one" in capsys.readouterr().err
    assert main(["data", "realism", str(tmp_path), "--dataset", "blt"]) == 2


# ----------------------------------------------------------------------------------- on a tiny twin

@pytest.fixture(scope="module")
def june_twin(tmp_path_factory):
    """The tiny TEMPO-VINE twin's first June campaign."""
    from vinebench.synth import generate

    out = tmp_path_factory.mktemp("twin") / "tempo"
    return generate("tempo-vine", out, "tiny", 0, quiet=True, only=(4,), workers=1)


@pytest.mark.integration
def test_realism_command_on_a_tiny_twin(june_twin, capsys):
    from vinebench.synth.realism import ray_heights

    assert main(["data", "realism", str(june_twin.root), "--json", "--every", "1"]) == 0
    docs = json.loads(capsys.readouterr().out)["stores"]
    assert len(docs) == 1
    doc = docs[0]
    assert doc["source"]["preset"] == "tiny" and doc["scene_measured"] is True
    assert doc["selection"]["row_bearing_deg"] == 0.0
    [june] = doc["months"]
    assert (june["month"], june["campaign"]) == (6, "2023-06-06")
    keys = {(g["sensor"], g["section"]) for g in june["scans"]}
    assert keys == {(s, p) for s in ("livox", "velodyne") for p in ("trellis", "pergola", "all")}
    for g in june["scans"]:
        assert g["campaign"] == "2023-06-06" and 0 < g["scans_measured"] <= g["scans_selected"]
        assert abs(sum(g["range_histogram"].values()) - 1) < 1e-3
        assert 0 <= g["far_off_axis_bins_non_empty"] <= 1 and g["returns_per_scan"]["median"] > 0
    by = {(g["sensor"], g["section"]): g for g in june["scans"]}
    parts = [by[("livox", s)]["scans_measured"] for s in ("trellis", "pergola")]
    assert by[("livox", "all")]["scans_measured"] == sum(parts)
    scene = june["scene"]
    assert scene["heights_m"] == list(ray_heights())
    one, three = (np.array(scene["trellis"][k]) for k in ("through_1_wall", "through_3_walls"))
    assert ((0 <= three) & (three <= one + 0.02) & (one <= 1)).all()
    assert 0 <= scene["pergola_roof"]["gap_fraction"] <= 1
    assert main(["data", "realism", str(june_twin.root), "--scans-only", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "2023-06-06" in text and "SC far bins %" in text and "not measured" in text


@pytest.mark.slow
def test_realism_of_a_preset_twin_builds_it_into_the_cache(capsys, isolated_cache):
    assert main(["data", "realism", "--preset", "tiny", "--dataset", "blt", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["stores"][0]
    assert doc["dataset"] == "blt" and str(isolated_cache) in doc["store"]
    assert [m["month"] for m in doc["months"]] == [3, 4, 5, 6, 7, 8, 9]
    assert "pergola_roof" not in doc["months"][0]["scene"]
