"""Faults a hostile but fair user meets: concurrent writers, damaged stores, unwritable folders,
bad checkpoints, corrupt caches, signals. Each is refused with one line naming the path and the
fix, or handled, and none leaves a wrong number or a half-written file behind."""

from __future__ import annotations

import errno
import json
import os
import signal
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bagfixtures import T0, write_recording
from conftest import make_store, scan_rows
from vinebench.cli import main
from vinebench.data.store import DatasetStore
from vinebench.data.store_write import RunData, write_store, writing
from vinebench.errors import DataError
from vinebench.sites import TEMPO_ZONE_CENTRES

CX, CY = TEMPO_ZONE_CENTRES[0]
TESTS = Path(__file__).resolve().parent
RUN = ["run", "--protocol", "tempo_livox_zones", "--quiet"]


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code: int, err: str, *needles: str) -> str:
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("vinebench: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def env_with(cache: Path, **more: str) -> dict:
    return {**os.environ, "VINEBENCH_CACHE": str(cache),
            "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]), **more}


def zone_runs(n: int = 30) -> dict:
    line = np.c_[np.full(n, CX), CY - n + 2.0 * np.arange(n)]
    return {("2024-02-15", "run1"): line, ("2024-02-15", "run2"): line + [0.5, 0.3]}


@pytest.fixture
def store(tmp_path) -> Path:
    return make_store(tmp_path / "store", zone_runs())


@pytest.fixture
def readonly_dir(tmp_path):
    """A folder no one can write into: a read-only mode where that binds (not root), the immutable
    attribute for root, or else /sys (a folder of the kernel's)."""
    path = tmp_path / "locked"
    path.mkdir()
    undo = None
    if os.geteuid() != 0:
        path.chmod(0o555)
        undo = lambda: path.chmod(0o755)  # noqa: E731
    elif subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0:
        undo = lambda: subprocess.run(["chattr", "-i", str(path)], check=True)  # noqa: E731
    else:
        path = Path("/sys")
    try:
        probe = path / "probe"
        probe.write_text("x")
    except OSError:
        pass
    else:
        probe.unlink()
        pytest.fail(f"{path} is writable after all")
    yield path
    if undo is not None:
        undo()


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# ---- silent wrong numbers ------------------------------------------------------------------------
def test_two_ingests_into_one_store_at_once_both_keep_every_run(tmp_path, isolated_cache):
    velodyne = write_recording(tmp_path / "bags" / "trellis" / "run1-velodyne", "mcap", "velodyne",
                               seconds=60)
    livox = write_recording(tmp_path / "bags" / "trellis" / "run1-livox", "mcap", "livox",
                            seconds=60)
    store = tmp_path / "s"
    procs = [subprocess.Popen([sys.executable, "-m", "vinebench", "data", "ingest", str(w.path),
                               "--dataset", "tempo-vine", "--sensor", sensor, "--out", str(store),
                               "--step", "0.2", "--quiet"],
                              env=env_with(isolated_cache), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
             for w, sensor in ((velodyne, "velodyne"), (livox, "livox"))]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    table = DatasetStore.open(store).table
    assert sorted(table["sensor"].unique()) == ["livox", "velodyne"]
    assert all(len(DatasetStore.open(store).cloud(i)) for i in range(len(table)))
    done = subprocess.run([sys.executable, "-m", "vinebench", "data", "verify", str(store), "--json"],
                          env=env_with(isolated_cache), capture_output=True, text=True)
    assert done.returncode == 0 and json.loads(done.stdout)["unreferenced"] == []


def test_a_writer_waits_for_the_one_holding_the_store_and_adds_to_what_it_committed(
        tmp_path, isolated_cache):
    bag = write_recording(tmp_path / "bags" / "trellis" / "run1", "mcap", "livox")
    store = tmp_path / "s"
    with writing(store):
        proc = subprocess.Popen([sys.executable, "-m", "vinebench", "data", "ingest", str(bag.path),
                                 "--dataset", "tempo-vine", "--sensor", "livox", "--out", str(store),
                                 "--quiet"], env=env_with(isolated_cache),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(3)
        assert proc.poll() is None, proc.communicate()
        rows = scan_rows("2022-06-14", "run7", np.array([[405150.0, 5025000.0]]))
        write_store(store, "tempo-vine", [RunData(rows, [np.ones((5, 4), np.float32)])])
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "waiting for store" in err, err
    assert set(DatasetStore.open(store).table["run"]) == {"run1", "run7"}


def test_a_reader_keeps_its_version_while_a_write_replaces_its_files(tmp_path):
    root = make_store(tmp_path / "s", zone_runs(10))
    reader = DatasetStore.open(root)
    before = [reader.cloud(i) for i in range(len(reader.table))]
    old_files = set((root / "scans").iterdir())
    runs = zone_runs(10)
    make_store(root, {key: xy + 3.0 for key, xy in runs.items()})  # both runs replaced
    assert not old_files & set((root / "scans").iterdir())  # the old files are gone ...
    assert all(np.array_equal(reader.cloud(i), c) for i, c in enumerate(before))  # ... yet readable
    assert DatasetStore.open(root).fingerprint != reader.fingerprint


@pytest.mark.parametrize("cut", ["row boundary", "mid-row", "empty"])
def test_an_index_that_does_not_match_the_fingerprint_is_refused(capsys, store, tmp_path, cut):
    meta = json.loads((store / "store.json").read_text())
    index = store / meta["index"]
    lines = index.read_text().splitlines(keepends=True)
    index.write_text({"row boundary": "".join(lines[:-5]), "mid-row": "".join(lines)[:-30],
                      "empty": ""}[cut])
    with pytest.raises(DataError, match="does not match the fingerprint"):
        DatasetStore.open(store)
    code, _, err = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "o")
    one_line_error(code, err, str(index), "does not match the fingerprint", "re-create")
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").rglob("*.json"))
    code, _, err = cli(capsys, "data", "info", store)
    one_line_error(code, err, str(index))


def _flip_scan_bytes(store: Path) -> Path:
    path = sorted((store / "scans").iterdir())[0]
    data = bytearray(path.read_bytes())
    data[2000:2016] = b"\x7f" * 16  # inside the points, not the header
    path.write_bytes(bytes(data))
    return path


def test_changed_bytes_in_a_scan_are_refused_and_never_reach_the_cache(capsys, store, tmp_path):
    args = (*RUN, "--method", "random", "--data", store)
    code, _, _ = cli(capsys, *args, "--out", tmp_path / "fresh", "--no-cache")
    assert code == 0
    fresh = json.loads(next((tmp_path / "fresh").rglob("*.json")).read_text())
    intact = (sorted((store / "scans").iterdir())[0]).read_bytes()
    damaged = _flip_scan_bytes(store)
    code, _, err = cli(capsys, *args, "--out", tmp_path / "o")
    one_line_error(code, err, str(damaged), "do not match their checksums", "data verify")
    assert not list(tmp_path.glob("o/**/*.json"))
    damaged.write_bytes(intact)
    code, _, _ = cli(capsys, *args, "--out", tmp_path / "o")
    assert code == 0
    again = json.loads(next((tmp_path / "o").rglob("*.json")).read_text())
    assert again["recall_at"] == fresh["recall_at"] and again["mrr"] == fresh["mrr"]


def test_data_verify_lists_every_damaged_file(capsys, tmp_path):
    runs = {("2024-02-15", f"run{k}"): np.c_[np.full(4, CX), CY + np.arange(4.0)] for k in range(4)}
    root = make_store(tmp_path / "s", runs)
    files = sorted((root / "scans").iterdir())
    code, out, _ = cli(capsys, "data", "verify", root)
    assert code == 0 and "is intact: 16 scans in 4 files" in out
    _flip_scan_bytes(root)                                   # files[0]: a scan's points changed
    files[1].write_bytes(files[1].read_bytes()[:-40])        # truncated
    files[2].unlink()                                        # gone
    (root / "scans" / ".x.tmp-leftover.npy").write_bytes(b"")
    code, out, _ = cli(capsys, "data", "verify", root, "--json")
    report = json.loads(out)
    assert code == 1 and not report["ok"]
    problems = {Path(d["file"]).name: d["problem"] for d in report["damaged"]}
    assert set(problems) == {f.name for f in files[:3]}
    assert "do not match their checksums" in problems[files[0].name]
    assert "is unreadable" in problems[files[1].name] or "points" in problems[files[1].name]
    assert problems[files[2].name] == "is missing"
    assert report["unreferenced"] == ["scans/.x.tmp-leftover.npy"]


# ---- tracebacks instead of messages --------------------------------------------------------------
def test_an_unwritable_out_is_refused_before_any_work(capsys, store, tmp_path, readonly_dir,
                                                      isolated_cache):
    base = (*RUN, "--method", "random")
    code, _, err = cli(capsys, *base, "--out", readonly_dir / "o")  # no --data: the twin
    one_line_error(code, err, str(readonly_dir / "o"), "cannot be written to")
    assert not (isolated_cache / "synth").exists()  # nothing was built
    (tmp_path / "file").write_text("x")
    code, _, err = cli(capsys, *base, "--data", store, "--out", tmp_path / "file")
    one_line_error(code, err, str(tmp_path / "file"), "is a file, not a folder")
    code, _, err = cli(capsys, "suite", "run", "paper_backbones", "--out", readonly_dir / "o")
    one_line_error(code, err, "cannot be written to")


def test_a_failed_write_of_the_record_says_so_and_leaves_nothing(capsys, store, tmp_path,
                                                                 monkeypatch):
    import vinebench.atomic as atomic

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full_disk)
    code, _, err = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "o")
    one_line_error(code, err, "No space left on device", "free some space")
    assert [p for p in (tmp_path / "o").rglob("*") if p.is_file()] == []


def test_an_unusable_cache_folder_is_refused_before_any_work(capsys, store, tmp_path, readonly_dir,
                                                             monkeypatch):
    monkeypatch.setenv("VINEBENCH_CACHE", str(readonly_dir))
    code, _, err = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "o")
    one_line_error(code, err, f"the cache folder {readonly_dir}", "VINEBENCH_CACHE")
    code, _, err = cli(capsys, *RUN, "--method", "random", "--out", tmp_path / "o", "--no-cache")
    one_line_error(code, err, f"the cache folder {readonly_dir}", "VINEBENCH_CACHE")  # twin: built there
    code, _, _ = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "o",
                     "--no-cache")
    assert code == 0  # with nothing to cache, the cache folder is not needed
    (tmp_path / "cachefile").write_text("x")
    monkeypatch.setenv("VINEBENCH_CACHE", str(tmp_path / "cachefile"))
    code, _, err = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "p")
    one_line_error(code, err, f"the cache folder {tmp_path / 'cachefile'} is a file")


def test_a_corrupt_descriptor_cache_is_set_aside_and_rebuilt(capsys, store, tmp_path,
                                                            isolated_cache):
    db = isolated_cache / "descriptors.sqlite"
    db.write_bytes(b"this is not a database" * 100)
    code, out, err = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "o")
    assert code == 0 and "R@1" in out
    assert "warning: the descriptor cache" in err and "starts anew" in err and "Traceback" not in err
    assert len(list(isolated_cache.glob("descriptors.sqlite.corrupt-*"))) == 1
    code, _, err = cli(capsys, *RUN, "--method", "random", "--data", store, "--out", tmp_path / "o",
                       "--overwrite", "always")
    assert code == 0 and err == ""


def test_ingest_and_synth_into_unwritable_folders_say_so(capsys, tmp_path, readonly_dir):
    bag = write_recording(tmp_path / "trellis" / "run1", "mcap", "livox")
    args = ("data", "ingest", bag.path, "--dataset", "tempo-vine", "--sensor", "livox", "--quiet")
    code, _, err = cli(capsys, *args, "--out", readonly_dir / "s")
    one_line_error(code, err, str(readonly_dir / "s"), "pick a folder you may write to")
    code, _, err = cli(capsys, "data", "synth", "--dataset", "blt", "--preset", "tiny", "--out",
                       readonly_dir / "twin", "--quiet")
    one_line_error(code, err, str(readonly_dir), "pick a folder you may write to")


def test_real_data_is_not_ingested_into_a_synthetic_twin(capsys, tmp_path):
    from vinebench.synth import build
    from vinebench.synth.presets import PRESETS

    twin = make_store(tmp_path / "twin", zone_runs(4))
    build._stamp_source(twin, build.source_info("tempo-vine", PRESETS["tiny"], 0))
    before = {p: p.read_bytes() for p in twin.rglob("*") if p.is_file()}
    bag = write_recording(tmp_path / "trellis" / "run1", "mcap", "livox")
    code, _, err = cli(capsys, "data", "ingest", bag.path, "--dataset", "tempo-vine", "--sensor",
                       "livox", "--out", twin, "--quiet")
    one_line_error(code, err, f"store {twin} is a synthetic twin", "pass a new folder as --out")
    assert {p: p.read_bytes() for p in twin.rglob("*") if p.is_file()} == before


def test_ingest_into_a_schema1_store_is_refused_before_decoding_and_changes_nothing(capsys,
                                                                                  tmp_path):
    old = tmp_path / "old"
    shutil.copytree(TESTS / "data" / "store-schema1", old)
    before = {p: p.read_bytes() for p in old.rglob("*") if p.is_file()}
    bag = write_recording(tmp_path / "trellis" / "run1", "mcap", "livox")
    code, _, err = cli(capsys, "data", "ingest", bag.path, "--dataset", "tempo-vine", "--sensor",
                       "livox", "--out", old, "--quiet")
    one_line_error(code, err, f"store {old} has schema 1", "ingest all its runs into a new store")
    after = {p: p.read_bytes() for p in old.rglob("*") if p.is_file() and p.name != ".lock"}
    assert after == before


def test_data_verify_checks_a_schema1_store_and_lists_its_damage(capsys, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(TESTS / "data" / "store-schema1", old)
    code, out, _ = cli(capsys, "data", "verify", old)
    assert code == 0 and "is intact: 5 scans in 2 files" in out
    path = sorted((old / "scans").iterdir())[1]
    data = bytearray(path.read_bytes())
    data[128 + 16 * 7] ^= 0x01  # the last bit of run2's scan 1, point 1, x: one float32 ulp
    path.write_bytes(bytes(data))
    code, out, _ = cli(capsys, "data", "verify", old, "--json")
    report = json.loads(out)
    assert code == 1 and [Path(d["file"]).name for d in report["damaged"]] == [path.name]
    assert "1 of its 2 scans do not match" in report["damaged"][0]["problem"]


def test_a_schema2_file_of_another_layout_or_a_changed_step_is_damage(capsys, tmp_path):
    runs = {("2024-02-15", f"run{k}"): np.c_[np.full(3, CX), CY + np.arange(3.0)] for k in range(2)}
    root = make_store(tmp_path / "s", runs)
    files = sorted((root / "scans").iterdir())
    n = len(np.load(files[0]))
    np.save(files[0], np.zeros((n // 2, 4), np.float32))  # the same bytes, as schema-1 float32
    code, out, _ = cli(capsys, "data", "verify", root, "--json")
    problems = {Path(d["file"]).name: d["problem"] for d in json.loads(out)["damaged"]}
    assert code == 1 and list(problems) == [files[0].name]
    assert "not (points,) int16 x, y, z and float16 intensity" in problems[files[0].name]
    code, _, err = cli(capsys, "data", "info", root)
    one_line_error(code, err, str(files[0]), "float32 array of shape", "re-create the store")


# ---- early and exact errors ----------------------------------------------------------------------
def _unreadable_file(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        path = tmp_path / "secret.pth"
        path.write_bytes(b"PK\x03\x04")
        path.chmod(0)
        return path
    return Path("/proc/self/mem")  # reading it from offset 0 fails, even for root


def test_bad_weights_and_devices_are_refused_before_the_twin_is_built(capsys, tmp_path,
                                                                      isolated_cache):
    import torch

    base = (*RUN, "--method", "minkunext_vine", "--out", tmp_path / "o")
    (tmp_path / "text.pth").write_text("these are not weights")
    (tmp_path / "dir.pth").mkdir()
    torch.save({"net": {"w": torch.zeros(2)}, "opt": object()}, tmp_path / "pickled.pth")
    cases = [
        (tmp_path / "absent.pth", "does not exist"),
        (tmp_path / "dir.pth", "is a directory, not a checkpoint file"),
        (_unreadable_file(tmp_path), "cannot be read"),
        (tmp_path / "text.pth", "is not a PyTorch checkpoint"),
        (tmp_path / "pickled.pth", "holds Python objects besides tensors"),
    ]
    for path, needle in cases:
        code, _, err = cli(capsys, *base, "--weights", path)
        line = one_line_error(code, err, str(path), needle)
        assert "weights_only=False" not in line
    code, _, err = cli(capsys, *base, "--recipe", "fast")
    one_line_error(code, err, "unknown recipe 'fast'")
    code, _, err = cli(capsys, *base, "--weights", tmp_path / "pickled.pth", "--epochs", "2")
    one_line_error(code, err, "--epochs trains a model, but --weights gives one")
    if not torch.cuda.is_available():
        code, _, err = cli(capsys, *base, "--device", "cuda")
        one_line_error(code, err, "sees no CUDA GPU", "--device cpu")
    assert not (isolated_cache / "synth").exists()  # none of them built the twin first


def test_commands_that_build_a_twin_check_their_arguments_first(capsys, tmp_path,
                                                                  isolated_cache):
    tiny = ("--preset", "tiny")
    cases = [
        (("bench", "verify", "--method", "nosuch", *tiny), "nosuch"),
        (("bench", "verify", "--repeats", "0", *tiny), "--repeats must be at least 1"),
        (("data", "realism", "--preset", "tiny", "--every", "0"), "--every and --max-scans"),
        (("run", "--method", "minkloc3dv2", "--protocol", "tempo_livox_zones", *tiny,
          "--validation", "1", "--out", tmp_path / "o"), "validation slice of 1 scans"),
        (("suite", "run", "seed_spread", *tiny, "--seed", "3", "--out", tmp_path / "o"),
         "leave out --seed"),
    ]
    for args, needle in cases:
        code, _, err = cli(capsys, *args)
        one_line_error(code, err, needle)
    assert not (isolated_cache / "synth").exists()


def test_data_info_on_a_missing_path_names_no_run_option(capsys, tmp_path):
    code, _, err = cli(capsys, "data", "info", tmp_path / "nope")
    line = one_line_error(code, err, str(tmp_path / "nope"), "does not exist")
    assert "--data" not in line


def test_keep_going_with_every_input_bad_counts_what_the_store_holds(capsys, tmp_path):
    good = write_recording(tmp_path / "trellis" / "run1", "mcap", "livox")
    store = tmp_path / "s"
    code, _, _ = cli(capsys, "data", "ingest", good.path, "--dataset", "tempo-vine", "--sensor",
                     "livox", "--out", store, "--quiet")
    held = len(DatasetStore.open(store).table)
    bad = write_recording(tmp_path / "trellis" / "run2.bag", "ros1", "livox",
                          t0_ns=T0 + 3600 * 10**9)
    bad.path.write_bytes(bad.path.read_bytes()[:200])
    code, out, err = cli(capsys, "data", "ingest", bad.path, "--dataset", "tempo-vine", "--sensor",
                         "livox", "--out", store, "--quiet", "--keep-going")
    one_line_error(code, err, "nothing was ingested")
    assert f"the store holds {held} scans" in out and held > 0


def test_library_warnings_do_not_reach_the_terminal(tmp_path, store, isolated_cache):
    code = ("import sys\n"
            "from vinebench.registry import methods\n"
            "methods.register('noisy', 'noisy_method:ENTRY', origin='tests')\n"
            "from vinebench.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    done = subprocess.run([sys.executable, "-W", "always", "-c", code, *RUN, "--method", "noisy",
                           "--data", str(store), "--out", str(tmp_path / "o")],
                          env=env_with(isolated_cache), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "Warning" not in done.stderr and done.stderr == ""


# ---- leftovers and signals -----------------------------------------------------------------------
def _wait_for(predicate, proc, seconds: float = 120.0) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline and proc.poll() is None and not predicate():
        time.sleep(0.1)
    assert proc.poll() is None, f"the process ended first: {proc.communicate()}"
    assert predicate(), "timed out"


def test_sigterm_ends_a_run_like_ctrl_c(tmp_path, isolated_cache):
    rng = np.random.default_rng(0)
    runs = zone_runs(40)
    clouds = {k: [rng.uniform(-15, 15, (3000, 4)).astype(np.float32) for _ in range(40)] for k in runs}
    store = make_store(tmp_path / "s", runs, clouds)
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "vinebench", *RUN, "--method", "fpfh", "--data",
                             str(store), "--out", str(out)], env=env_with(isolated_cache),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: (isolated_cache / "descriptors.sqlite").exists(), proc)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated; nothing half-written was kept" in err and "Traceback" not in err
    assert not out.exists() or [p for p in out.rglob("*") if p.is_file()] == []


def test_a_repeated_sigterm_lets_the_first_ones_clean_up_finish(capsys):
    from vinebench.cli import run_command

    steps = []

    def command(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
            steps.append("not reached")
        except BaseException:
            os.kill(os.getpid(), signal.SIGTERM)  # a supervisor that sends it again
            for _ in range(100):
                time.sleep(0.001)
            steps.append("cleaned up")
            raise

    before = signal.getsignal(signal.SIGTERM)
    assert run_command(command, None) == 143
    assert steps == ["cleaned up"]
    assert "terminated; nothing half-written was kept" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) == before


def test_sigterm_ends_a_synth_build_and_removes_its_folders(tmp_path, isolated_cache):
    out = tmp_path / "twins" / "tempo"
    proc = subprocess.Popen([sys.executable, "-m", "vinebench", "data", "synth", "--dataset",
                             "tempo-vine", "--preset", "tiny", "--out", str(out), "--quiet",
                             "--workers", "2"],
                            env=env_with(isolated_cache), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: any((tmp_path / "twins").glob(".tempo.synth-*/bags")), proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert list((tmp_path / "twins").iterdir()) == [] and "Traceback" not in err
    import tempfile
    assert not list(Path(tempfile.gettempdir()).glob(f"vinebench-ingest-{proc.pid}-*"))
    time.sleep(0.5)
    ps = subprocess.run(["ps", "-o", "pid=", "--ppid", str(proc.pid)], capture_output=True, text=True)
    assert ps.stdout.strip() == ""  # no worker outlives it


def test_leftovers_of_killed_processes_are_removed(tmp_path, monkeypatch):
    import tempfile

    from vinebench.synth import build
    from vinebench.tempdirs import make_temp_dir

    pid = dead_pid()
    stale = tmp_path / f".tempo.synth-{pid}-abc"
    (stale / "bags").mkdir(parents=True)
    alive = tmp_path / f".tempo.synth-{os.getpid()}-abc"
    alive.mkdir()
    fresh = build._build_folder(tmp_path, ".tempo.synth-")
    assert not stale.exists() and alive.exists() and fresh.exists()
    spill = Path(tempfile.gettempdir()) / f"vinebench-ingest-{pid}-xyz"
    spill.mkdir()
    make_temp_dir(None, "vinebench-ingest-").rmdir()
    assert not spill.exists()


def test_a_killed_writer_leaves_no_unreferenced_files_after_the_next_write(tmp_path):
    root = make_store(tmp_path / "s", zone_runs(5))
    script = ("import sys, time, numpy as np\n"
              "from conftest import scan_rows\n"
              "from vinebench.data.store_write import RunData, write_store\n"
              "xy = np.c_[np.full(3, 405156.0), 5025041.0 + np.arange(3.0)]\n"
              "def runs():\n"
              "    yield RunData(scan_rows('2024-06-01', 'run1', xy), [np.ones((9, 4), np.float32)] * 3)\n"
              "    print('written', flush=True)\n"
              "    time.sleep(600)\n"
              "    yield from ()\n"
              f"write_store({str(root)!r}, 'tempo-vine', runs())\n")
    proc = subprocess.Popen([sys.executable, "-c", script], env=env_with(tmp_path / "c"),
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "written"
    proc.kill()
    proc.wait()
    assert len(list((root / "scans").iterdir())) == 3  # the killed writer's run file is left ...
    make_store(root, {("2024-07-01", "run1"): np.c_[np.full(2, CX), CY + np.arange(2.0)]})
    names = {f"scans/{p.name}" for p in (root / "scans").iterdir()}
    assert names == set(DatasetStore.open(root).table["path"])  # ... until the next write


def test_stores_records_and_twins_get_the_users_umask(capsys, tmp_path, monkeypatch):
    from vinebench.synth import build
    from vinebench.synth.presets import PRESETS

    previous = os.umask(0o022)
    try:
        root = make_store(tmp_path / "s", zone_runs(5))
        code, _, _ = cli(capsys, *RUN, "--method", "random", "--data", root, "--out", tmp_path / "o")
        assert code == 0

        def fake_build(dataset, out, p, seed, **kw):
            make_store(Path(out) / "store", zone_runs(3))
            build._stamp_source(Path(out) / "store", build.source_info(dataset, p, seed))
            (Path(out) / "synth.json").write_text("{}")

        monkeypatch.setattr(build, "build", fake_build)
        build.generate("tempo-vine", tmp_path / "twin", PRESETS["tiny"], 0, quiet=True)
    finally:
        os.umask(previous)
    for path in [*root.rglob("*"), *(tmp_path / "o").rglob("*"), tmp_path / "twin",
                 *(tmp_path / "twin").rglob("*")]:
        mode = stat.S_IMODE(path.stat().st_mode)
        assert mode == (0o755 if path.is_dir() else 0o644), (path, oct(mode))


def test_bench_verify_times_reads_and_a_run_both_ways(capsys, store, tmp_path):
    code, out, _ = cli(capsys, "bench", "verify", "--method", "random", "--data", store,
                       "--repeats", "1", "--output", tmp_path / "verify.json", "--json")
    doc = json.loads(out[:out.rindex("}") + 1])
    assert code == 0 and len(doc["rows"]) == 5 and doc["read_overhead"] > 0
    assert doc["fingerprint"] == DatasetStore.open(store).fingerprint


def test_the_descriptor_cache_never_serves_descriptors_of_changed_code(store, tmp_path,
                                                                       monkeypatch):
    import importlib

    from vinebench import hashing
    from vinebench.registry import methods
    from vinebench.runner import RunOptions, run

    source = TESTS / "oracle_method.py"
    plugin = tmp_path / "plugin"
    plugin.mkdir()
    (plugin / "changing_method.py").write_text(source.read_text())
    monkeypatch.syspath_prepend(str(plugin))
    methods.register("changing", "changing_method:ENTRY", origin="tests")
    try:
        opts = RunOptions(method="changing", protocol="tempo_livox_zones", data=store,
                          out=tmp_path / "o", quiet=True, overwrite="always")
        first = run(opts).record
        assert run(opts).record["timings"]["scans_embedded"] == 0  # all from the cache
        (plugin / "changing_method.py").write_text(source.read_text().replace(
            "c[0, :2]", "0.0 * c[0, :2]"))  # the same config, other descriptors
        importlib.reload(importlib.import_module("changing_method"))
        methods.unregister("changing")
        methods.register("changing", "changing_method:ENTRY", origin="tests")
        hashing._code_hash.cache_clear()
        changed = run(opts).record
        assert changed["timings"]["scans_from_cache"] == 0
        assert changed["method"]["config_hash"] == first["method"]["config_hash"]
        assert changed["recall_at"] != first["recall_at"]
    finally:
        methods.unregister("changing")


def test_a_descriptor_cache_locked_by_another_process_is_waited_for_and_never_set_aside(
        tmp_path, monkeypatch):
    # Two processes opening a new cache at once: switching it to WAL reports "database is
    # locked" at once, without the connection's timeout.
    import sqlite3

    import vinebench.cache as cache_module
    from vinebench.cache import DescriptorCache
    from vinebench.errors import DataError

    path = tmp_path / "descriptors.sqlite"
    DescriptorCache(path).close()
    real = DescriptorCache._connect
    calls = {"n": 0}

    def locked_for(times):
        def connect(self):
            calls["n"] += 1
            if calls["n"] <= times:
                raise sqlite3.OperationalError("database is locked")
            return real(self)
        return connect

    monkeypatch.setattr(cache_module.time, "sleep", lambda s: None)
    monkeypatch.setattr(DescriptorCache, "_connect", locked_for(2))
    cache = DescriptorCache(path)
    assert cache.count() == 0 and calls["n"] == 3
    cache.close()
    calls["n"] = 0
    monkeypatch.setattr(DescriptorCache, "_connect", locked_for(10 ** 6))
    with pytest.raises(DataError, match="stayed locked by another process .*--no-cache"):
        DescriptorCache(path)
    assert path.exists() and not list(tmp_path.glob("descriptors.sqlite.corrupt-*"))
