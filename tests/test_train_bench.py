"""`vinebench bench train`: its rows and options (tiny sizes; speed is measured, never tested)."""

from __future__ import annotations

import json

import pytest

from vinebench.cli import main
from vinebench.errors import VinebenchError
from vinebench.bench.train import parse_batches


@pytest.mark.integration
def test_bench_train_rows_come_from_one_child_per_batch_size(tmp_path, capsys):
    out = tmp_path / "train.json"
    code = main(["bench", "train", "--method", "minkloc3dv2", "--batch-sizes", "4,8", "--chunk", "4",
                 "--points", "300", "--steps", "1", "--threads", "1", "--output", str(out), "--json"])
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["benchmark"] == "train" and doc["omp_wait_policy"]
    rows = doc["rows"]
    assert [(r["method"], r["batch"], r["chunk"]) for r in rows] == [("minkloc3dv2", 4, 4),
                                                                    ("minkloc3dv2", 8, 4)]
    for r in rows:
        assert r["clouds_per_s"] > 0 and r["rss_peak_mb"] >= r["rss_base_mb"] > 0
        assert r["train_mb"] == pytest.approx(r["rss_peak_mb"] - r["rss_base_mb"], abs=0.11)
        assert r["voxels"] > 0 and r["threads"] == 1
    assert json.loads(capsys.readouterr().out)["rows"] == rows


def test_bench_train_options_are_checked():
    with pytest.raises(VinebenchError, match="even numbers"):
        parse_batches("4,7")
    code = main(["bench", "train", "--method", "scan_context", "--batch-sizes", "4", "--output",
                 "/dev/null"])
    assert code == 2


@pytest.mark.integration
def test_bench_train_times_a_point_network_on_whole_tuples(tmp_path, capsys):
    out = tmp_path / "train.json"
    code = main(["bench", "train", "--method", "pointnetvlad", "--batch-sizes", "20", "--output",
                 str(out)])
    assert code == 2 and "multiples of 22" in capsys.readouterr().err
    code = main(["bench", "train", "--method", "pointnetvlad", "--batch-sizes", "22", "--chunk", "11",
                 "--points", "2000", "--steps", "1", "--threads", "1", "--output", str(out)])
    assert code == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert (row["batch"], row["chunk"], row["voxels"]) == (22, 11, None) and row["clouds_per_s"] > 0
