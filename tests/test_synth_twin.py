"""The synthetic twins end to end: bags in the real layout, ingested by the real ingest, cached.

Fast tests build the tiny preset for a few campaigns (one module-scoped build per dataset); the
whole tiny twins, built twice for determinism and timed, are in the slow tests.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vinebench.data.store import DatasetStore
from vinebench.errors import VinebenchError
from vinebench.synth.presets import PRESETS

TEMPO_ONLY = (0, 5)   # February and the last June
BLT_ONLY = (0, 7)


@pytest.fixture(scope="module")
def tempo_twin(tmp_path_factory):
    from vinebench.synth import generate

    out = tmp_path_factory.mktemp("twin") / "tempo"
    t0 = time.perf_counter()
    store = generate("tempo-vine", out, "tiny", 0, quiet=True, only=TEMPO_ONLY)
    return out, store, time.perf_counter() - t0


@pytest.fixture(scope="module")
def blt_twin(tmp_path_factory):
    from vinebench.synth import generate

    out = tmp_path_factory.mktemp("twin") / "blt"
    return out, generate("blt", out, "tiny", 0, quiet=True, only=BLT_ONLY)


@pytest.mark.integration
def test_tempo_twin_store_structure(tempo_twin):
    from vinebench.sites import TEMPO_ZONE_CENTRES, TEMPO_ZONE_HALF_WIDTH

    out, store, _ = tempo_twin
    t = store.table
    assert store.dataset == "tempo-vine" and store.synthetic
    src = store.meta["source"]
    assert src["generator"] == "vinebench.synth" and src["preset"] == "tiny" and src["seed"] == 0
    assert isinstance(src["version"], int) and src["ingest"]["made_by"] == "vinebench data ingest"
    assert set(t["sensor"]) == {"livox", "velodyne"}
    assert sorted(t["campaign"].unique()) == ["2023-02-21", "2023-06-27"]
    assert set(t["site"]) == {"aglie"} and set(t["utm_zone"]) == {32}
    runs = set(map(tuple, t[["section", "campaign", "run"]].drop_duplicates().to_numpy()))
    assert runs == {("trellis", "2023-02-21", "run1"), ("trellis", "2023-02-21", "run2"),
                    ("pergola", "2023-02-21", "run1"), ("pergola", "2023-02-21", "run2"),
                    ("trellis", "2023-06-27", "run1"), ("trellis", "2023-06-27", "run2"),
                    ("trellis", "2023-06-27", "run3"), ("pergola", "2023-06-27", "run1"),
                    ("pergola", "2023-06-27", "run2")}
    assert set(t.loc[t["campaign"] == "2023-06-27", "month"]) == {6}
    # Livox scans every ~25 m along the runs (tiny), each zone holding scans of several runs
    for ce, cn in TEMPO_ZONE_CENTRES:
        inside = (np.abs(t["easting"] - ce) < TEMPO_ZONE_HALF_WIDTH) & \
                 (np.abs(t["northing"] - cn) < TEMPO_ZONE_HALF_WIDTH)
        assert t[inside].groupby(["section", "campaign", "run"]).ngroups >= 4
    one = t[(t["run"] == "run1") & (t["section"] == "trellis") & (t["sensor"] == "livox")]
    gaps = np.hypot(np.diff(one["easting"]), np.diff(one["northing"]))
    assert 20 < float(np.median(gaps)) < 30
    assert (t["fix_status"] >= 0).all()
    # the ingest removed the Livox's empty returns and kept the sensor-frame points
    c = store.cloud(int(np.flatnonzero(t["sensor"] == "livox")[3]))
    assert c.dtype == np.float32 and c.shape[1] == 4 and (np.abs(c[:, :3]).sum(axis=1) > 0).all()
    assert 500 < len(c) < 5000
    assert np.linalg.norm(c[:, :3], axis=1).max() < 71


@pytest.mark.integration
def test_tempo_bags_have_the_real_layout(tempo_twin):
    from rosbags.rosbag2 import Reader

    from vinebench.data import livox

    out, store, _ = tempo_twin
    bags = sorted(p.parent for p in (out / "bags").rglob("metadata.yaml"))
    rel = [b.relative_to(out / "bags").as_posix() for b in bags]
    assert len(bags) == 9
    assert any(r.startswith("tempo-vine/2023-02-21/vineyard/run1/rosbag2_2023_02_21-") for r in rel)
    assert any(r.startswith("tempo-vine/2023-06-27/pergola/run2/rosbag2_2023_06_27-") for r in rel)
    assert all(list(b.glob("*.mcap")) for b in bags)
    with Reader(bags[0]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {"/velodyne/velodyne_points": "sensor_msgs/msg/PointCloud2",
                         "/livox/lidar": "livox_ros_driver2/msg/CustomMsg",
                         "/piksi/navsatfix": "sensor_msgs/msg/NavSatFix"}
        ts = livox.typestore(False)
        fixes, vlp, lvx = [], None, None
        last = 0
        for conn, t, raw in reader.messages():
            assert t >= last
            last = t
            if conn.topic == "/piksi/navsatfix":
                fixes.append(ts.deserialize_cdr(raw, conn.msgtype))
            elif conn.topic == "/velodyne/velodyne_points" and vlp is None:
                vlp = ts.deserialize_cdr(raw, conn.msgtype)
            elif conn.topic == "/livox/lidar" and lvx is None:
                lvx = livox.decode_cdr(raw)
    fields = {f.name: (f.offset, f.datatype) for f in vlp.fields}
    assert fields == {"x": (0, 7), "y": (4, 7), "z": (8, 7), "intensity": (12, 7),
                      "ring": (16, 4), "time": (18, 7)}
    assert vlp.point_step == 22 and vlp.height == 1 and vlp.header.frame_id == "velodyne"
    assert lvx.point_num == len(lvx.points) == 5000          # the tiny preset's Livox mode
    assert (lvx.points["x"] == 0).any()                       # no-return points are in the message
    assert set(np.unique(lvx.points["line"])) == {0, 1, 2, 3}
    stamps = np.array([f.header.stamp.sec + f.header.stamp.nanosec * 1e-9 for f in fixes])
    assert np.allclose(np.diff(stamps), 0.2, atol=1e-6)       # 5 Hz
    status = np.array([f.status.status for f in fixes])
    assert (status == 2).mean() > 0.7 and set(status) <= {-1, 0, 1, 2}
    assert all(f.position_covariance_type == 2 for f in fixes)


@pytest.mark.integration
def test_presets_set_each_sensors_resolution(tmp_path, monkeypatch):
    from dataclasses import replace

    from rosbags.rosbag2 import Reader

    from vinebench.data import livox
    from vinebench.synth import build, presets

    assert build.source_info("tempo-vine", presets.PRESETS["default"], 0)["resolution"] == {
        "livox": "full", "velodyne": "low"}
    mixed = replace(presets.PRESETS["tiny"], name="mixed", sensor_resolution={"livox": "full"})
    monkeypatch.setitem(presets.PRESETS, "mixed", mixed)
    out = tmp_path / "mixed"
    store = build.generate("tempo-vine", out, "mixed", 0, quiet=True, workers=1, only=(2,))
    assert set(store.table["sensor"]) == {"livox", "velodyne"}
    assert store.meta["source"]["resolution"] == {"livox": "full", "velodyne": "low"}
    bag = next(p.parent for p in (out / "bags").rglob("metadata.yaml"))
    widths, livox_points = set(), set()
    with Reader(bag) as reader:
        ts = livox.typestore(False)
        for conn, _, raw in reader.messages():
            if conn.topic == "/velodyne/velodyne_points":
                widths.add(ts.deserialize_cdr(raw, conn.msgtype).width)
            elif conn.topic == "/livox/lidar":
                livox_points.add(int(livox.decode_cdr(raw).point_num))
    assert livox_points == {20_000}                       # the Livox at full resolution
    assert widths and max(widths) <= 16 * 900             # the VLP-16's 0.4-degree mode


@pytest.mark.integration
def test_blt_twin_ros1_bags_and_store(blt_twin):
    from rosbags.rosbag1 import Reader

    from vinebench.data import livox

    out, store = blt_twin
    bags = sorted((out / "bags").rglob("*.bag"))
    assert len(bags) == 2
    for b in bags:
        assert b.parent.name == b.stem and b.parent.parent.name == "ktima"
    with Reader(bags[0]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {"/os_cloud_node/points": "sensor_msgs/msg/PointCloud2",
                         "/gps/fix": "sensor_msgs/msg/NavSatFix"}
        conn = next(c for c in reader.connections if c.topic == "/os_cloud_node/points")
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = livox.typestore(True).deserialize_ros1(raw, conn.msgtype)
    assert (msg.height, msg.width, msg.point_step) == (16, 512, 48)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity", "t", "reflectivity",
                                            "ring", "ambient", "range"]
    t = store.table
    assert store.dataset == "blt" and store.synthetic and set(t["sensor"]) == {"ouster"}
    assert set(t["site"]) == {"ktima"} and set(t["utm_zone"]) == {34}
    assert set(t["run"]) == {"run1"} and t["campaign"].nunique() == 2
    assert set(t["month"]) == {3, 6}


@pytest.mark.integration
def test_zone_protocols_run_on_the_twin(tempo_twin, blt_twin, tmp_path):
    from vinebench.eval.groundtruth import true_matches
    from vinebench.eval.metrics import needed_k, pair_metrics, summarise
    from vinebench.eval.ranking import rank
    from vinebench.registry import build_method, protocol
    from vinebench.runner import RunOptions, run

    # the runner's record says the data was a synthetic twin and which one
    rec = run(RunOptions(method="scan_context", protocol="blt_zones", data=blt_twin[1].root,
                         out=tmp_path, quiet=True, cache=False)).record
    assert rec["dataset"]["synthetic"] is True and rec["dataset"]["name"] == "blt"
    assert rec["dataset"]["source"]["generator"] == "vinebench.synth"
    assert rec["dataset"]["source"]["preset"] == "tiny" and rec["queries_evaluated"] > 10
    # the TEMPO-VINE zone protocols split the twin unchanged (evaluated here with the eval API)
    store = tempo_twin[1]
    method = build_method("scan_context")
    for name in ("tempo_livox_zones", "tempo_velo_zones"):
        p = protocol(name)
        table = p.select(store.table)
        rows = store.table.index[(store.table["sensor"] == p.sensor)].to_numpy()
        desc = np.asarray(method.embed([store.cloud(int(r)) for r in rows]), np.float32)
        xy = table[["easting", "northing"]].to_numpy()
        (split,) = p.splits(table)
        assert len(split.train) > 0 and len(split.pairs) >= 6
        pairs = [pair_metrics(pr.label, rank(desc[pr.database], desc[pr.queries], "cosine",
                                             needed_k(len(pr.database))),
                              true_matches(xy[pr.database], xy[pr.queries], 5.0), len(pr.database))
                 for pr in split.pairs]
        s = summarise(pairs)
        assert s.queries_evaluated > 20 and 0 < s.recall_at[0] <= 100


@pytest.mark.integration
def test_same_seed_same_scans_other_seed_other_scans(tempo_twin, tmp_path):
    from vinebench.synth import generate

    _, first, _ = tempo_twin
    again = generate("tempo-vine", tmp_path / "again", "tiny", 0, quiet=True, only=(0,), workers=1)
    feb = first.table[first.table["campaign"] == "2023-02-21"].reset_index(drop=True)
    cols = ["scan_id", "timestamp", "easting", "northing", "fix_status", "count", "sha"]
    assert feb[cols].equals(again.table[cols].reset_index(drop=True))
    other = generate("blt", tmp_path / "other", "tiny", 1, quiet=True, only=(0,))
    base = generate("blt", tmp_path / "base", "tiny", 0, quiet=True, only=(0,))
    assert not set(other.table["sha"]) & set(base.table["sha"])
    assert other.fingerprint != base.fingerprint


@pytest.mark.integration
def test_one_sensors_build_writes_the_same_scans_as_the_whole_build(tempo_twin, tmp_path):
    from vinebench.synth import generate

    _, whole, _ = tempo_twin
    feb = whole.table[whole.table["campaign"] == "2023-02-21"]
    for sensor in ("livox", "velodyne"):
        alone = generate("tempo-vine", tmp_path / sensor, "tiny", 0, quiet=True, only=(0,),
                         workers=1, sensors=(sensor,))
        assert set(alone.table["sensor"]) == {sensor}
        mine = feb[feb["sensor"] == sensor].reset_index(drop=True)
        assert len(mine) > 20 and mine.equals(alone.table.reset_index(drop=True))
        bag = next((tmp_path / sensor / "bags").rglob("metadata.yaml")).read_text()
        assert ("/livox/lidar" in bag) == (sensor == "livox")
        assert ("/velodyne/velodyne_points" in bag) == (sensor == "velodyne")


def test_a_build_of_a_sensor_the_dataset_lacks_is_refused(tmp_path):
    from vinebench.synth import generate

    with pytest.raises(VinebenchError, match="has no sensor ouster: use one or more of velodyne, livox"):
        generate("tempo-vine", tmp_path / "out", "tiny", 0, quiet=True, only=(0,),
                 sensors=("ouster",))
    assert not (tmp_path / "out").exists()


def test_generate_refuses_a_non_empty_out_and_cleans_up_on_failure(tmp_path, monkeypatch):
    from vinebench.synth import build

    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(VinebenchError, match="not empty"):
        build.generate("tempo-vine", tmp_path / "full", "tiny")

    def boom(*a, **k):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(build, "build", boom)
    with pytest.raises(RuntimeError):
        build.generate("tempo-vine", tmp_path / "new", "tiny")
    assert not (tmp_path / "new").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["full"]
    with pytest.raises(VinebenchError, match="unknown preset"):
        build.generate("tempo-vine", tmp_path / "n2", "huge")


def _fake(calls: list, delay: float = 0.0, fail: list | None = None):
    import pandas as pd

    from vinebench.data.store_write import RunData, write_store
    from vinebench.synth import build

    def fake(dataset, out, preset="default", seed=0, **kw):
        calls.append((dataset, preset.name, seed))
        time.sleep(delay)
        if fail:
            fail.pop()
            raise KeyboardInterrupt  # as if the user pressed Ctrl-C mid-build
        rows = pd.DataFrame({"scan_id": ["a"], "site": "aglie", "section": "trellis",
                             "campaign": "2023-02-21", "date": "2023-02-21", "month": 2,
                             "run": "run1", "sensor": "livox", "timestamp": [1.0],
                             "easting": [405150.0], "northing": [5025100.0], "utm_zone": 32,
                             "fix_status": 2})
        write_store(Path(out) / "store", dataset, [RunData(rows, [np.ones((5, 4), np.float32)])],
                    synthetic=True)
        build._stamp_source(Path(out) / "store", build.source_info(dataset, preset, seed))
        (Path(out) / "synth.json").write_text("{}")
        return {}

    return fake


def test_default_store_is_built_once_and_cached(monkeypatch, isolated_cache):
    from vinebench.synth import build

    calls: list = []
    monkeypatch.setattr(build, "build", _fake(calls))
    a = build.default_store("tempo-vine", "tiny", 0)
    b = build.default_store("tempo-vine", "tiny", 0)
    assert calls == [("tempo-vine", "tiny", 0)]
    assert a.root == b.root == (isolated_cache / "synth"
                                / build.cache_key("tempo-vine", PRESETS["tiny"], 0))
    assert f"v{build.GENERATOR_VERSION}" in a.root.name and a.synthetic
    build.default_store("tempo-vine", "tiny", 3)          # another seed: another twin
    build.default_store("tempo-vine", "default", 0)       # another preset: another twin
    assert len(calls) == 3 and len({c for c in calls}) == 3
    # a cached twin of another generator version is not used
    meta = json.loads((a.root / "store.json").read_text())
    meta["source"]["version"] = -1
    (a.root / "store.json").write_text(json.dumps(meta))
    build.default_store("tempo-vine", "tiny", 0)
    assert len(calls) == 4


def test_interrupted_build_leaves_nothing_used(monkeypatch, isolated_cache):
    from vinebench.synth import build

    calls: list = []
    monkeypatch.setattr(build, "build", _fake(calls, fail=[True]))
    with pytest.raises(KeyboardInterrupt):
        build.default_store("blt", "tiny", 0)
    base = isolated_cache / "synth"
    assert not (base / build.cache_key("blt", PRESETS["tiny"], 0)).exists()
    assert not list(base.glob(".*.build-*"))
    store = build.default_store("blt", "tiny", 0)          # the next call builds it anew
    assert len(calls) == 2 and store.dataset == "blt"
    # leftovers of a killed builder (no cleanup ran) are removed by the next builder
    key = build.cache_key("blt", PRESETS["tiny"], 5)
    (base / f".{key}.build-dead").mkdir()
    (base / f".{key}.build-dead" / "half.mcap").write_bytes(b"x")
    build.default_store("blt", "tiny", 5)
    assert not (base / f".{key}.build-dead").exists()


def test_a_build_into_a_log_says_so_and_shows_its_progress(monkeypatch, isolated_cache):
    """Under nohup, a batch job or CI (stderr a file) the notice is written and the build's bar
    is not silenced: it writes a line every 30 s there (vinebench.progress)."""
    import io

    from vinebench.synth import build

    class Log(io.StringIO):
        def isatty(self) -> bool:
            return False

    calls: list = []
    fake = _fake(calls)
    quiet_given: list = []
    monkeypatch.setattr(build, "build",
                        lambda *a, **kw: quiet_given.append(kw.get("quiet", False)) or fake(*a, **kw))
    log = Log()
    monkeypatch.setattr(sys, "stderr", log)
    build.default_store("blt", "tiny", 2)
    assert quiet_given == [False]
    target = isolated_cache / "synth" / build.cache_key("blt", PRESETS["tiny"], 2)
    assert (f"vinebench: building the synthetic blt twin (preset tiny, seed 2) into {target}; "
            "this happens once") in log.getvalue()


def test_concurrent_callers_build_once(monkeypatch, isolated_cache):
    from vinebench.synth import build

    calls: list = []
    monkeypatch.setattr(build, "build", _fake(calls, delay=0.5))
    got: list = []
    threads = [threading.Thread(target=lambda: got.append(build.default_store("tempo-vine", "tiny", 9)))
               for _ in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(calls) == 1 and len(got) == 3 and len({s.root for s in got}) == 1


def test_runner_uses_the_twin_when_no_data_is_given(monkeypatch):
    import importlib

    import vinebench.synth as synth
    from vinebench import runner

    importlib.import_module("vinebench.synth.build")
    seen = []
    monkeypatch.setattr(synth.build, "default_store",
                        lambda d, p, seed=0, **kw: seen.append((d, p.name)) or "S", raising=True)
    assert runner.open_data(None, "blt") == "S"
    assert runner.open_data(None, "tempo-vine", synth.PRESETS["tiny"]) == "S"
    assert seen == [("blt", "default"), ("tempo-vine", "tiny")]


def test_data_synth_command(capsys, tmp_path, monkeypatch):
    from vinebench.cli import main
    from vinebench.synth import build

    calls: list = []
    monkeypatch.setattr(build, "build", _fake(calls))
    assert main(["data", "synth", "--dataset", "blt", "--preset", "tiny", "--seed", "4", "--out",
                 str(tmp_path / "twin"), "--quiet", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert calls == [("blt", "tiny", 4)]
    assert doc["scans"] == 1 and doc["source"]["preset"] == "tiny" and doc["source"]["seed"] == 4
    assert DatasetStore.open(tmp_path / "twin" / "store").synthetic
    assert main(["data", "synth", "--dataset", "blt", "--preset", "tiny", "--out",
                 str(tmp_path / "twin")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vinebench: error: --out") and "not empty" in err and err.count("\n") == 1


@pytest.mark.slow
def test_tiny_twins_whole_deterministic_small_and_fast(tmp_path):
    from vinebench.synth import generate

    for dataset in ("tempo-vine", "blt"):
        t0 = time.perf_counter()
        a = generate(dataset, tmp_path / f"{dataset}-a", "tiny", 0, quiet=True)
        seconds = time.perf_counter() - t0
        b = generate(dataset, tmp_path / f"{dataset}-b", "tiny", 0, quiet=True, workers=1)
        assert a.fingerprint == b.fingerprint
        assert a.table["sha"].equals(b.table["sha"])
        size = sum(f.stat().st_size for f in a.root.rglob("*") if f.is_file())
        assert size < 200e6
        assert seconds < 60
        assert a.table["campaign"].nunique() == 11


@pytest.mark.integration
def test_a_twin_built_for_one_sensor_gains_the_other_without_rebuilding_it(
        tiny_twins_cache, tmp_path, monkeypatch, capfd):
    from vinebench.data.store import DatasetStore
    from vinebench.synth import default_store
    from vinebench.synth.build import cache_key
    from vinebench.synth.presets import preset

    full = DatasetStore.open(tiny_twins_cache / "synth" / cache_key("tempo-vine", preset("tiny"), 0))
    assert full.sensors == ("livox", "velodyne")
    monkeypatch.setenv("VINEBENCH_CACHE", str(tmp_path / "cache"))
    livox = default_store("tempo-vine", "tiny", 0, sensors=("livox",))
    assert DatasetStore.open(livox.root).sensors == ("livox",)
    assert livox.fingerprint == full.for_sensors(["livox"]).fingerprint
    kept = {p.name: p.stat().st_ino for p in (livox.root / "scans").iterdir()}
    capfd.readouterr()
    velodyne = default_store("tempo-vine", "tiny", 0, sensors=("velodyne",))
    assert "adding the velodyne scans" in capfd.readouterr().err
    whole = DatasetStore.open(velodyne.root)
    # the same twin as one built whole, the Livox scan files kept as they were (hard links)
    assert whole.fingerprint == full.fingerprint
    assert velodyne.fingerprint == full.for_sensors(["velodyne"]).fingerprint
    now = {p.name: p.stat().st_ino for p in (whole.root / "scans").iterdir()}
    assert kept and all(now[name] == ino for name, ino in kept.items())
    source = whole.meta["source"]
    assert source["sensors"] == ["velodyne", "livox"]
    assert [b["sensors"] for b in source["builds"]] == [["livox"], ["velodyne"]]
    assert default_store("tempo-vine", "tiny", 0).fingerprint == full.fingerprint
    assert "building" not in capfd.readouterr().err
    assert not [p for p in (tmp_path / "cache" / "synth").iterdir() if ".build-" in p.name]
