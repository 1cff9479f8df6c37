"""Bad input: each case gets one clear `vinebench: error:` line naming the file, exit code 2, and
leaves the store as it was; --keep-going ingests the rest and lists what was skipped."""

import json
from pathlib import Path

import numpy as np
import pytest

from bagfixtures import T0, write_recording
from vinebench.cli import main
from vinebench.data.navsatfix import NAVSATFIX
from vinebench.data.store import DatasetStore

TEMPO = ("--dataset", "tempo-vine", "--sensor", "livox")


def ingest(capsys, *args):
    rc = main(["data", "ingest", *map(str, args), "--quiet"])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_error(rc, err, *needles):
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vinebench: error: "), err
    for n in needles:
        assert n in lines[0], lines[0]
    assert "Traceback" not in err


def _truncate(path: Path, frac: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * frac)])


def _damage(path: Path, at: float, n: int = 200) -> None:
    data = bytearray(path.read_bytes())
    i = int(len(data) * at)
    data[i:i + n] = b"\x13" * n
    path.write_bytes(bytes(data))


@pytest.fixture
def trellis(tmp_path):
    return tmp_path / "trellis"


@pytest.mark.parametrize("container, damage, needle", [
    ("ros1", lambda p: _truncate(p, 0.5), "its index (kept at the end of the file) is missing"),
    ("ros1-bz2", lambda p: _truncate(p, 0.97), "its index (kept at the end of the file)"),
    ("ros1-lz4", lambda p: _damage(p, 0.3), "cannot read its messages"),
    ("mcap", lambda p: _truncate(p / "run1.mcap", 0.6), "does not end with an MCAP footer"),
    ("mcap", lambda p: _damage(p / "run1.mcap", 0.3), "the bag is corrupt (damaged chunks)"),
    ("sqlite3", lambda p: _damage(p / "run1.db3", 0.2, 4000), "malformed"),
], ids=["ros1-truncated", "ros1-bz2-truncated", "ros1-lz4-damaged", "mcap-truncated",
        "mcap-damaged", "sqlite3-damaged"])
def test_truncated_or_corrupt_bags_name_the_file_and_what_is_wrong(trellis, capsys, container,
                                                                   damage, needle):
    name = "run1.bag" if container.startswith("ros1") else "run1"
    w = write_recording(trellis / name, container, "livox")
    damage(w.path)
    rc, out, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), needle, "--keep-going")
    assert not (trellis.parent / "s").exists()


def test_files_that_are_not_bags(tmp_path, capsys):
    (tmp_path / "trellis").mkdir()
    junk = tmp_path / "trellis" / "junk.bag"
    junk.write_bytes(b"not a bag at all" * 64)
    rc, _, err = ingest(capsys, junk, *TEMPO, "--out", tmp_path / "s")
    assert_one_error(rc, err, str(junk), "wrong file magic")
    empty = tmp_path / "trellis" / "empty.mcap"
    empty.write_bytes(b"")
    rc, _, err = ingest(capsys, empty, *TEMPO, "--out", tmp_path / "s")
    assert_one_error(rc, err, str(empty), "the file is empty")
    text = tmp_path / "notes.txt"
    text.write_text("x")
    rc, _, err = ingest(capsys, text, *TEMPO, "--out", tmp_path / "s")
    assert_one_error(rc, err, str(text), "is not a ROS bag")
    rc, _, err = ingest(capsys, tmp_path / "missing.bag", *TEMPO, "--out", tmp_path / "s")
    assert_one_error(rc, err, "missing.bag does not exist")
    (tmp_path / "nothing").mkdir()
    rc, _, err = ingest(capsys, tmp_path / "nothing", *TEMPO, "--out", tmp_path / "s")
    assert_one_error(rc, err, "nothing holds no ROS bag")


def test_keep_going_ingests_the_rest_and_lists_what_was_skipped(trellis, capsys):
    good = write_recording(trellis / "run1", "mcap", "livox")
    bad = write_recording(trellis / "run2.bag", "ros1", "livox", t0_ns=T0 + 3600 * 10**9)
    _truncate(bad.path, 0.5)
    rc, out, err = ingest(capsys, trellis, *TEMPO, "--out", trellis.parent / "s", "--keep-going")
    assert rc == 3, err  # done, but not everything: scripts can tell
    assert "skipped" in out and str(bad.path) in out and "its index" in out
    assert "ingested 1 run(s)" in out
    t = DatasetStore.open(trellis.parent / "s").table
    assert set(t["run"]) == {"run1"}
    rc = main(["data", "ingest", str(trellis), *TEMPO, "--out", str(trellis.parent / "s2"),
               "--keep-going", "--quiet", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 3 and rep["runs"] == 1 and rep["skipped"] == 1
    skipped = [i for i in rep["inputs"] if i["error"]]
    assert skipped[0]["input"] == str(bad.path) and "truncated" in skipped[0]["error"]
    assert good.path.name == "run1"


def test_keep_going_with_nothing_left_fails_and_writes_nothing(trellis, capsys):
    bad = write_recording(trellis / "run2.bag", "ros1", "livox")
    _truncate(bad.path, 0.5)
    rc, out, err = ingest(capsys, trellis, *TEMPO, "--out", trellis.parent / "s", "--keep-going")
    assert_one_error(rc, err, "nothing was ingested", "all 1 input(s) failed")
    assert str(bad.path) in out  # the summary lists it
    assert not (trellis.parent / "s").exists()


def test_a_failed_ingest_leaves_an_existing_store_as_it_was(trellis, capsys):
    write_recording(trellis / "run1", "mcap", "livox")
    store = trellis.parent / "s"
    assert ingest(capsys, trellis / "run1", *TEMPO, "--out", store)[0] == 0
    before = {p.relative_to(store): p.read_bytes() for p in store.rglob("*") if p.is_file()}
    write_recording(trellis / "run2", "mcap", "livox", t0_ns=T0 + 3600 * 10**9)
    bad = write_recording(trellis / "run3.bag", "ros1-lz4", "livox", t0_ns=T0 + 7200 * 10**9)
    _damage(bad.path, 0.3)
    rc, _, err = ingest(capsys, trellis, *TEMPO, "--out", store)  # run2 fine, run3 damaged
    assert_one_error(rc, err, str(bad.path))
    after = {p.relative_to(store): p.read_bytes() for p in store.rglob("*") if p.is_file()}
    assert after == before


def test_no_gnss_topic(trellis, capsys):
    w = write_recording(trellis / "run1", "mcap", "livox", with_gnss=False)
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), "no GNSS topic: looked for sensor_msgs/msg/NavSatFix",
                     "/livox/lidar (livox_ros_driver2/msg/CustomMsg)")


def test_a_gnss_topic_without_messages(trellis, capsys):
    def empty_gnss(w):
        w._writer.add_connection("/piksi/navsatfix", NAVSATFIX, typestore=w.store)

    w = write_recording(trellis / "run1", "mcap", "livox", with_gnss=False, extra=empty_gnss)
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), "/piksi/navsatfix has no messages: no fix at all")


def test_no_usable_fix_at_all(trellis, capsys):
    w = write_recording(trellis / "run1", "sqlite3", "livox", status=-1)
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), "no usable GNSS fix on /piksi/navsatfix",
                     "all 51 fixes were dropped (no fix (status < 0): 51)")


def test_clouds_empty_after_filtering(trellis, capsys):
    w = write_recording(trellis / "run1", "mcap", "velodyne", empty_clouds=True)
    rc, _, err = ingest(capsys, w.path, "--dataset", "tempo-vine", "--sensor", "velodyne",
                        "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), "sampled scans on /velodyne/velodyne_points are empty "
                                           "after removing zero and NaN points")


def test_scans_and_fixes_that_do_not_overlap_in_time(trellis, capsys):
    w = write_recording(trellis / "run1", "mcap", "livox", gnss_offset_s=5000)
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), "do not overlap in time")


def test_a_clock_that_jumps_back_is_an_error(trellis, capsys):
    stamps = T0 + np.round((np.arange(100) + 0.37) / 10 * 1e9).astype(np.int64)
    stamps[30:] -= 20 * 10**9  # from scan 30 on, stamped 20 s earlier
    w = write_recording(trellis / "run1", "mcap", "livox", scan_stamps=stamps)
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, str(w.path), "70 of the 100 scans on /livox/lidar are stamped "
                                           "earlier than a scan before them: the clock jumped back")


def test_a_topic_of_the_wrong_type(trellis, capsys):
    w = write_recording(trellis / "run1", "mcap", "livox")
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s",
                        "--lidar-topic", "/piksi/navsatfix")
    assert_one_error(rc, err, "topic /piksi/navsatfix is sensor_msgs/msg/NavSatFix, not a livox "
                              "lidar topic", "--lidar-topic")
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s",
                        "--gnss-topic", "/livox/lidar")
    assert_one_error(rc, err, "topic /livox/lidar is livox_ros_driver2/msg/CustomMsg, not a GNSS")
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s",
                        "--lidar-topic", "/livox/points")
    assert_one_error(rc, err, "has no topic '/livox/points' (--lidar-topic); its topics are:")


def test_ambiguous_topics_list_the_candidates_and_an_override_resolves(trellis, capsys):
    def second_cloud(w):
        from bagfixtures import VELODYNE_DTYPE, structured, scan_points

        for k in range(3):
            w.write_pointcloud2("/points_b", T0 + k * 10**8, structured(scan_points(k), VELODYNE_DTYPE))

    w = write_recording(trellis / "run1", "mcap", "ouster", lidar_topic="/points_a",
                        extra=second_cloud, site="aglie")
    args = ("--dataset", "tempo-vine", "--sensor", "velodyne", "--out", trellis.parent / "s")
    rc, _, err = ingest(capsys, w.path, *args)
    assert_one_error(rc, err, "2 sensor_msgs/msg/PointCloud2 topics could be the velodyne lidar: "
                              "/points_a, /points_b; choose one with --lidar-topic")
    rc, out, err = ingest(capsys, w.path, *args, "--lidar-topic", "/points_a")
    assert rc == 0, err
    assert DatasetStore.open(trellis.parent / "s").table["sensor"].unique().tolist() == ["velodyne"]


def test_two_navsatfix_topics_are_ambiguous(trellis, capsys):
    def second_gnss(w):
        w.write_navsatfix("/ublox/fix", T0, 45.37, 7.78)

    w = write_recording(trellis / "run1", "mcap", "livox", extra=second_gnss)
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s")
    assert_one_error(rc, err, "2 sensor_msgs/msg/NavSatFix topics could be the GNSS: "
                              "/piksi/navsatfix, /ublox/fix; choose one with --gnss-topic")
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", trellis.parent / "s",
                        "--gnss-topic", "/piksi/navsatfix")
    assert rc == 0, err


def test_the_wrong_sensor_or_dataset(trellis, capsys):
    w = write_recording(trellis / "run1", "mcap", "livox")
    rc, _, err = ingest(capsys, w.path, "--dataset", "blt", "--sensor", "livox",
                        "--out", trellis.parent / "s")
    assert_one_error(rc, err, "blt has no livox scans", "--sensor")
    rc, _, err = ingest(capsys, w.path, "--dataset", "tempo-vine", "--sensor", "velodyne",
                        "--out", trellis.parent / "s")
    assert_one_error(rc, err, "no velodyne lidar topic: looked for sensor_msgs/msg/PointCloud2")
    k = write_recording(trellis.parent / "blt" / "x.bag", "ros1", "ouster", site="ktima")
    rc, _, err = ingest(capsys, k.path, "--dataset", "tempo-vine", "--sensor", "velodyne",
                        "--out", trellis.parent / "s", "--lidar-topic", "/os_cloud_node/points",
                        "--mapping", _mapping(trellis.parent, {"x": {"section": "trellis"}}))
    assert_one_error(rc, err, "fixes at longitude 22.9", "UTM zone 32", "--dataset")


def _mapping(folder: Path, doc) -> Path:
    path = folder / "names.json"
    path.write_text(json.dumps(doc))
    return path


def test_bad_out_folders_and_options(tmp_path, capsys):
    w = write_recording(tmp_path / "trellis" / "run1", "mcap", "livox")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("x")
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", busy)
    assert_one_error(rc, err, "is a folder with other files in it, not a dataset store")
    assert (busy / "thesis.tex").exists() and len(list(busy.iterdir())) == 1
    rc, _, err = ingest(capsys, w.path, *TEMPO, "--out", tmp_path / "s", "--step", "0")
    assert_one_error(rc, err, "--step must be a positive distance")
    assert ingest(capsys, w.path, *TEMPO, "--out", tmp_path / "s")[0] == 0
    rc, _, err = ingest(capsys, w.path, "--dataset", "blt", "--sensor", "ouster",
                        "--out", tmp_path / "s")
    assert_one_error(rc, err, "holds dataset 'tempo-vine', not 'blt'")
    rc = main(["data", "info", str(tmp_path / "nope")])
    assert_one_error(rc, capsys.readouterr().err, "does not exist")


def test_an_interrupted_ingest_leaves_the_store_as_it_was(trellis, capsys, monkeypatch):
    import vinebench.data.sources as sources

    write_recording(trellis / "run1", "mcap", "livox")
    store = trellis.parent / "s"
    assert ingest(capsys, trellis / "run1", *TEMPO, "--out", store)[0] == 0
    before = {p.relative_to(store): p.read_bytes() for p in store.rglob("*") if p.is_file()}
    write_recording(trellis / "run2", "mcap", "livox", t0_ns=T0 + 3600 * 10**9)
    calls = []

    def decode_then_interrupt(raw, msgtype, ros1):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C while scans are being decoded
        return real(raw, msgtype, ros1)

    real = sources.decode_cloud
    monkeypatch.setattr(sources, "decode_cloud", decode_then_interrupt)
    rc, _, err = ingest(capsys, trellis, *TEMPO, "--out", store, "--step", "0.5")
    assert rc == 130 and "interrupted" in err
    after = {p.relative_to(store): p.read_bytes() for p in store.rglob("*") if p.is_file()}
    assert after == before
    calls.clear()  # and a new store is not created at all
    rc, _, _ = ingest(capsys, trellis / "run2", *TEMPO, "--out", trellis.parent / "new")
    assert rc == 130 and not (trellis.parent / "new").exists()
