"""The command line: one-line actionable errors for bad input, never a traceback."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import make_store
from vinebench.cli import main
from vinebench.sites import TEMPO_ZONE_CENTRES

CX, CY = TEMPO_ZONE_CENTRES[0]


def run_cli(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, pattern):
    assert code == 2
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("vinebench: error: "), err
    assert pattern in lines[0], lines[0]


def test_run_prints_headline_table_and_record_path(capsys, zone_store, tmp_path):
    code, out, _ = run_cli(capsys, "run", "--method", "random", "--protocol", "tempo_livox_zones",
                           "--data", str(zone_store), "--out", str(tmp_path / "o"), "--quiet")
    assert code == 0
    assert "R@1" in out and "R@1%" in out and "MRR" in out
    path = tmp_path / "o" / "tempo-vine" / "tempo_livox_zones" / "random.json"
    assert f"record: {path}" in out and path.is_file()
    code, out, _ = run_cli(capsys, "run", "--method", "random", "--protocol", "tempo_livox_zones",
                           "--data", str(zone_store), "--out", str(tmp_path / "o"), "--quiet")
    assert code == 0 and "nothing to do" in out


@pytest.mark.parametrize("args, pattern", [
    (["--method", "scan_contxt", "--protocol", "tempo_livox_zones"], "unknown method 'scan_contxt'; did you mean 'scan_context'"),
    (["--method", "random", "--protocol", "tempo_livox"], "unknown protocol 'tempo_livox'; did you mean"),
])
def test_unknown_names(capsys, tmp_path, args, pattern):
    code, _, err = run_cli(capsys, "run", *args, "--out", str(tmp_path), "--quiet")
    assert_one_line_error(code, err, pattern)


def test_missing_and_empty_data_folders(capsys, tmp_path):
    base = ["run", "--method", "random", "--protocol", "tempo_livox_zones", "--out", str(tmp_path / "o"), "--quiet"]
    code, _, err = run_cli(capsys, *base, "--data", str(tmp_path / "nope"))
    assert_one_line_error(code, err, f"data folder {tmp_path / 'nope'} does not exist")
    (tmp_path / "empty").mkdir()
    code, _, err = run_cli(capsys, *base, "--data", str(tmp_path / "empty"))
    assert_one_line_error(code, err, "is empty")


def bad_cloud_store(tmp_path, cloud):
    line = np.c_[np.full(4, CX), CY + 2.0 * np.arange(4)]
    runs = {("2024-02-15", "run1"): line, ("2024-02-15", "run2"): line}
    clouds = {k: [np.ones((10, 4), np.float32) * i for i in range(4)] for k in runs}
    clouds[("2024-02-15", "run2")][3] = cloud
    return make_store(tmp_path / "bad", runs, clouds)


@pytest.mark.parametrize("cloud, pattern", [
    (np.zeros((0, 4), np.float32), "scan 2024-02-15_run2_livox_3 of"),
    (np.full((5, 4), np.nan, np.float32), "all 5 points are NaN or infinite"),
])
def test_empty_and_all_nan_clouds(capsys, tmp_path, cloud, pattern):
    store = bad_cloud_store(tmp_path, cloud)
    code, _, err = run_cli(capsys, "run", "--method", "random", "--protocol", "tempo_livox_zones",
                           "--data", str(store), "--out", str(tmp_path / "o"), "--quiet")
    assert_one_line_error(code, err, pattern)
    assert not (tmp_path / "o" / "tempo-vine").exists() or not list((tmp_path / "o").rglob("*.json"))


def test_an_unreadable_record(capsys, zone_store, tmp_path):
    path = tmp_path / "o" / "tempo-vine" / "tempo_livox_zones" / "random.json"
    path.parent.mkdir(parents=True)
    path.write_text("{\"schema_version\": 1")
    code, _, err = run_cli(capsys, "run", "--method", "random", "--protocol", "tempo_livox_zones",
                           "--data", str(zone_store), "--out", str(tmp_path / "o"), "--quiet")
    assert_one_line_error(code, err, f"record {path} is not valid JSON")
    assert path.read_text() == "{\"schema_version\": 1"  # not replaced behind the user's back


def test_a_run_killed_midway_leaves_no_record_and_the_rerun_completes(tmp_path, isolated_cache):
    cx, cy = CX, CY
    line = np.c_[np.full(40, cx), cy - 20 + 1.0 * np.arange(40)]
    rng = np.random.default_rng(0)
    runs = {("2024-02-15", "run1"): line, ("2024-02-15", "run2"): line + 0.2}
    clouds = {k: [rng.uniform(-15, 15, (3000, 4)).astype(np.float32) for _ in range(40)] for k in runs}
    store = make_store(tmp_path / "s", runs, clouds)
    out = tmp_path / "o"
    args = [sys.executable, "-m", "vinebench", "run", "--method", "fpfh", "--protocol",
            "tempo_livox_zones", "--data", str(store), "--out", str(out), "--quiet"]
    env = {**os.environ, "VINEBENCH_CACHE": str(isolated_cache)}
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    db = isolated_cache / "descriptors.sqlite"
    deadline = time.time() + 120
    embedded = 0
    while time.time() < deadline and proc.poll() is None and embedded == 0:
        time.sleep(0.2)
        if db.exists():
            try:
                with sqlite3.connect(db, timeout=1) as con:
                    embedded = con.execute("SELECT COUNT(*) FROM descriptors").fetchone()[0]
            except sqlite3.OperationalError:
                pass
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 0 < embedded < 80
    assert list(out.rglob("*.json")) == []
    done = subprocess.run(args, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "tempo-vine" / "tempo_livox_zones" / "fpfh.json").read_text())
    assert record["timings"]["scans_from_cache"] >= embedded
    assert record["timings"]["scans_from_cache"] + record["timings"]["scans_embedded"] == 80
