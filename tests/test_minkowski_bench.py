"""`vinebench bench latency` and `bench engine`: rows and options (tiny sizes; speed is not tested)."""

from __future__ import annotations

import json
import os

import pytest
import torch

from vinebench.bench import MODULES
from vinebench.bench.engine import measure as engine_measure
from vinebench.bench.latency import measure as latency_measure
from vinebench.bench.latency import parse_sizes, random_clouds
from vinebench.cli import main
from vinebench.errors import VinebenchError


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_benchmarks_are_registered():
    assert "vinebench.bench.latency" in MODULES and "vinebench.bench.engine" in MODULES


def test_latency_rows_side_by_side_for_both_inputs():
    rows = latency_measure(["minkloc3dv2", "minkunext_vine"], [300, 600], device="cpu",
                           input_kind="seed", warmup=0, repeats=2)
    assert [(r["method"], r["points"]) for r in rows] == [
        ("minkloc3dv2", 300), ("minkunext_vine", 300), ("minkloc3dv2", 600), ("minkunext_vine", 600)]
    for r in rows:
        assert {"method", "points", "median_ms", "min_ms", "device"} <= set(r)
        assert 0 < r["min_ms"] <= r["median_ms"] and r["device"].startswith("cpu")
        assert r["voxels"] == r["points"]  # 1 cm voxels in metres: every point its own voxel
    assert rows[0]["vs_first"] == 1.0
    mixed = latency_measure(["minkloc3dv2", "minkunext_vine"], [300], device="cpu",
                            warmup=0, repeats=1, order="interleaved")
    assert [r["method"] for r in mixed] == ["minkloc3dv2", "minkunext_vine"]
    with pytest.raises(VinebenchError, match="--order"):
        latency_measure(["minkloc3dv2"], [300], order="random")
    piped = latency_measure(["minkloc3dv2"], [600], device="cpu", input_kind="pipeline",
                            warmup=0, repeats=1)
    assert piped[0]["voxels"] < 600 and piped[0]["input"] == "pipeline"


def test_latency_clouds_follow_the_seed_and_sizes_are_checked():
    (c,) = random_clouds(1, 1000, seed=0)
    assert c.shape == (1000, 3) and c.min() >= 4.0 and c.max() < 50.0
    assert parse_sizes("2048, 4096") == [2048, 4096]
    with pytest.raises(VinebenchError):
        parse_sizes("20x")
    with pytest.raises(VinebenchError, match="unknown method"):
        latency_measure(["no_such_method"], [10])


def test_latency_command_writes_json(tmp_path, capsys):
    out = tmp_path / "lat.json"
    assert main(["bench", "latency", "--method", "minkloc3dv2", "--points", "200", "--repeats", "1",
                 "--warmup", "0", "--device", "cpu", "--json", "--output", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["benchmark"] == "latency" and doc["rows"][0]["points"] == 200
    assert json.loads(capsys.readouterr().out)["rows"] == doc["rows"]


def test_embed_benchmark_splits_a_stores_scans_into_read_preprocess_network(tmp_path, zone_store):
    out = tmp_path / "embed.json"
    assert main(["bench", "embed", "--method", "minkloc3dv2,random", "--data", str(zone_store),
                 "--scans", "3", "--output", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["omp_wait_policy"] == os.environ["OMP_WAIT_POLICY"]  # PASSIVE unless set
    learned, handcrafted = doc["rows"]
    assert learned["scans"] == 3 and learned["points_per_scan"] == 200
    assert set(learned["split"]) == {"read", "preprocess", "network", "other"}
    assert learned["split"]["preprocess"] > 0 and learned["split"]["network"] > 0
    assert 0 < learned["bound_s"] and learned["scans_per_s"] > 0
    # a method without an input step: all of embed() is its descriptor, no compute bound
    assert handcrafted["split"]["preprocess"] == 0 and handcrafted["bound_s"] is None
    # the network's products replayed alone, on top of the reading
    assert learned["unavoidable_s"] > learned["split"]["read"]
    assert learned["unavoidable_share"] == pytest.approx(
        learned["unavoidable_s"] * learned["scans_per_s"] / learned["scans"])
    assert handcrafted["unavoidable_s"] is None and handcrafted["unavoidable_share"] is None


def test_engine_rows_compare_each_convolution_with_its_matmuls():
    rows = engine_measure("minkloc3dv2", points=400, input_kind="pipeline", repeats=1)
    layers = rows[:-1]
    assert rows[-1]["layer"] == "total" and len(layers) == 21
    assert {r["layer"] for r in layers} >= {"backbone.conv0", "backbone.tconvs.1",
                                            "backbone.blocks.0.0.conv1"}
    for r in layers:
        assert r["conv_ms"] > 0 and r["matmul_ms"] > 0 and r["ratio"] > 0
    with pytest.raises(VinebenchError, match="sparse networks"):
        engine_measure("scan_context", points=10)
