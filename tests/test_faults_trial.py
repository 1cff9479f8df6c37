"""Faults of a hostile but fair user's second trial: edited records, records of other inputs,
descriptors at extreme scales, non-finite and out-of-range options, reports that must not lose a
user's files or be left half-replaced, damaged scans behind a warm cache, strays in a store,
malformed descriptor files, and messages that must point at the right fix."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import make_store, scan_rows
from test_faults import RUN, cli, one_line_error, store, zone_runs  # noqa: F401 (fixture)
from vinebench import results
from vinebench.data.store_write import RunData, write_store
from vinebench.errors import DataError, RecordError
from vinebench.runner import RunOptions, run

TESTS = Path(__file__).resolve().parent
PROTOCOL = "tempo_livox_zones"


def edit(path: Path, change) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def files_of(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))


# --- 1. a record whose numbers were edited by hand ---------------------------------------------

@pytest.fixture
def edited(capsys, store, tmp_path) -> Path:
    out = tmp_path / "out"
    code, _, err = cli(capsys, *RUN, "--method", "scan_context", "--data", store, "--out", out)
    assert code == 0, err
    path = results.record_path(out, "tempo-vine", PROTOCOL, "scan_context")

    def change(doc):
        doc["recall_at"][0] = 99.0
        doc["mrr"] = 0.99
    edit(path, change)
    return path


def test_an_edited_record_is_not_reused_by_a_rerun(capsys, store, edited):
    code, out, err = cli(capsys, *RUN, "--method", "scan_context", "--data", store,
                         "--out", edited.parent.parent.parent)
    one_line_error(code, err, str(edited), "disagree with its per-query detail", "recall_at[0]",
                   "--overwrite always")
    assert "99.00" not in out


def test_an_edited_record_is_missing_in_the_suite_status(capsys, edited):
    code, out, _ = cli(capsys, "suite", "status", "paper_backbones", "--out",
                       edited.parent.parent.parent)
    assert code == 0
    line = next(line for line in out.splitlines() if "scan_context" in line and PROTOCOL in line)
    assert "missing" in line and "99.00" not in line and "disagree" in line


def test_an_edited_record_is_skipped_by_the_report_and_is_a_check_problem(capsys, edited, tmp_path):
    from vinebench.regression.invariants import check_folder

    root = edited.parent.parent.parent
    code, out, err = cli(capsys, "report", "--results", root, "--out", tmp_path / "report",
                         "--format", "md", "--only", "leaderboard")
    assert code == 0
    assert f"skipped {root.name}/tempo-vine/{PROTOCOL}/scan_context.json" in err
    assert "disagree with its per-query detail" in err and out.startswith("0 records")
    (problem,) = check_folder(root)
    assert problem.path == edited and "mrr" in problem.message or "recall_at[0]" in problem.message


def test_a_split_or_prefix_number_edited_is_refused_too(store, tmp_path):
    opts = RunOptions(method="scan_context", protocol=PROTOCOL, data=store, out=tmp_path / "o",
                      quiet=True)
    path = run(opts).path
    results.load(path)
    edit(path, lambda d: d["splits"][0].update(queries_evaluated=d["splits"][0]["queries_evaluated"]))
    results.load(path)  # unchanged numbers still load
    edit(path, lambda d: d["splits"][0].update(recall_at_1pct=1.0))
    with pytest.raises(RecordError, match="split .* recall_at_1pct: stored 1"):
        results.load(path)


def test_every_committed_record_agrees_with_its_detail():
    from vinebench.record_numbers import mismatches

    repo = TESTS.parent / "results"
    loaded = 0
    for path, record in results.iter_records(repo, on_error=lambda p, e: None):
        assert mismatches(record) == [], path
        loaded += 1
    assert loaded >= 40


# --- 2. --overwrite never and a record of other inputs ------------------------------------------

def test_overwrite_never_refuses_a_record_of_another_data_store(capsys, store, tmp_path):
    out = tmp_path / "out"
    assert cli(capsys, *RUN, "--method", "scan_context", "--data", store, "--out", out)[0] == 0
    path = results.record_path(out, "tempo-vine", PROTOCOL, "scan_context")
    before = path.read_bytes()
    other = make_store(tmp_path / "other", zone_runs(26))
    code, stdout, err = cli(capsys, *RUN, "--method", "scan_context", "--data", other, "--out", out,
                            "--overwrite", "never")
    one_line_error(code, err, str(path), "another --data store", f"the record's is {store.name}",
                   f"this run's {other.name}", "--overwrite never keeps it")
    assert stdout == "" and path.read_bytes() == before


def ids_of(capsys, store: Path, tmp_path: Path) -> list[str]:
    ids = tmp_path / "ids.txt"
    assert cli(capsys, "export", "--protocol", PROTOCOL, "--data", store, "--format", "ids",
               "--out", ids)[0] == 0
    return ids.read_text().split()


def test_overwrite_never_refuses_a_record_of_another_descriptors_file(capsys, store, tmp_path):
    ids = ids_of(capsys, store, tmp_path)
    rng = np.random.default_rng(0)
    first, second = tmp_path / "a.npy", tmp_path / "b.npy"
    np.save(first, rng.normal(size=(len(ids), 8)).astype(np.float32))
    np.save(second, rng.normal(size=(len(ids), 8)).astype(np.float32))
    out = tmp_path / "out"
    args = (*RUN, "--method", "precomputed", "--similarity", "euclidean", "--data", store,
            "--out", out)
    assert cli(capsys, *args, "--descriptors", first)[0] == 0
    path = results.record_path(out, "tempo-vine", PROTOCOL, "precomputed")
    before = path.read_bytes()
    code, stdout, err = cli(capsys, *args, "--descriptors", second, "--overwrite", "never")
    one_line_error(code, err, "another --descriptors file", str(first), str(second))
    assert stdout == "" and path.read_bytes() == before
    code, stdout, _ = cli(capsys, *args, "--descriptors", first, "--overwrite", "never")
    assert code == 0 and "complete; nothing to do" in stdout


# --- 3. descriptors at extreme scales -----------------------------------------------------------

@pytest.mark.parametrize("scale", [1e19, 1e20, 1e-25, 1e-40])
def test_the_ranking_of_precomputed_descriptors_does_not_depend_on_their_scale(capsys, store,
                                                                               tmp_path, scale):
    ids = ids_of(capsys, store, tmp_path)
    desc = np.random.default_rng(1).normal(size=(len(ids), 16))
    recalls = []
    for name, values in (("one", desc), ("scaled", desc * scale)):
        path = tmp_path / f"{name}.npy"
        np.save(path, values)
        rec = run(RunOptions(method="precomputed", protocol=PROTOCOL, data=store, quiet=True,
                             out=tmp_path / name, descriptors=path, similarity="euclidean")).record
        recalls.append((rec["recall_at"], rec["mrr"]))
    assert recalls[0] == recalls[1]


# --- 4. non-finite numbers and JSON ---------------------------------------------------------------

@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_a_non_finite_number_option_is_refused(capsys, store, value):
    with pytest.raises(SystemExit) as exc:
        cli(capsys, "data", "realism", store, f"--row-bearing={value}", "--json")
    out, err = capsys.readouterr()
    assert exc.value.code == 2 and out == ""
    assert err.startswith("vinebench: error: argument --row-bearing:") and err.count("\n") == 1
    assert "not a finite number" in err


def test_no_option_of_any_command_takes_a_plain_float():
    import ast

    plain = [f"{path.relative_to(TESTS.parent)}:{node.lineno}"
             for folder in ("benchmark", "methods", "protocols")
             for path in (TESTS.parent / folder).rglob("*.py")
             for node in ast.walk(ast.parse(path.read_text()))
             if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_argument"
             and any(k.arg == "type" and getattr(k.value, "id", None) == "float"
                     for k in node.keywords)]
    assert plain == []  # each takes options.finite_float


def test_every_json_the_package_writes_refuses_nan():
    import ast

    missing = []
    for folder in ("benchmark", "methods", "protocols"):
        for path in (TESTS.parent / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr in ("dumps", "dump")
                        and getattr(node.func.value, "id", None) == "json"
                        and not any(k.arg == "allow_nan" and getattr(k.value, "value", None) is False
                                    for k in node.keywords)):
                    missing.append(f"{path.relative_to(TESTS.parent)}:{node.lineno}")
    assert missing == []


# --- 9. out-of-range seeds and shards -----------------------------------------------------------

@pytest.mark.parametrize("args", [
    ("train", "--method", "minkloc3dv2", "--protocol", PROTOCOL),
    ("run", "--method", "minkloc3dv2", "--protocol", PROTOCOL),
    ("run", "--method", "scan_context", "--protocol", PROTOCOL),
    ("suite", "run", "paper_backbones"),
])
@pytest.mark.parametrize("seed", ["-1", str(2**70)])
def test_a_seed_out_of_range_is_refused_before_any_work(capsys, tmp_path, args, seed):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        cli(capsys, *args, "--seed", seed, "--out", out)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("vinebench: error: argument --seed:")
    assert "give a seed from 0 to 4294967295" in err and not out.exists()


def test_data_synth_with_a_seed_out_of_range_leaves_no_folder(capsys, tmp_path):
    out = tmp_path / "twin"
    with pytest.raises(SystemExit) as exc:
        cli(capsys, "data", "synth", "--dataset", "blt", "--preset", "tiny", "--seed", "-1",
            "--out", out)
    assert exc.value.code == 2 and "argument --seed" in capsys.readouterr().err
    assert not out.exists()


def test_a_run_through_the_api_refuses_an_out_of_range_seed(store, tmp_path):
    from vinebench.errors import VinebenchError

    with pytest.raises(VinebenchError, match="--seed -1: give a seed from 0"):
        run(RunOptions(method="scan_context", protocol=PROTOCOL, data=store, seed=-1,
                       out=tmp_path / "out", quiet=True))
    assert not (tmp_path / "out").exists()


def test_a_shard_count_beyond_any_suite_is_refused_at_once(capsys, tmp_path):
    code, _, err = cli(capsys, "suite", "run", "paper_backbones", "--shard", "1/10000000000",
                       "--out", tmp_path / "out")
    one_line_error(code, err, "--shard '1/10000000000'", "N is at most 10000")
    assert not (tmp_path / "out").exists()


# --- 5, 6. a report keeps the user's files and is replaced whole ---------------------------------

@pytest.fixture
def records(store, tmp_path) -> Path:
    out = tmp_path / "results"
    run(RunOptions(method="scan_context", protocol=PROTOCOL, data=store, out=out, quiet=True))
    return out


def report(records: Path, out: Path, **kw):
    from vinebench.report.build import build_report

    return build_report([records], out, formats=("md", "csv", "html"), **kw)


def test_a_report_removes_only_the_files_an_earlier_report_recorded_as_its_own(records, tmp_path):
    from vinebench.report.build import MANIFEST

    out = tmp_path / "report"
    mine = {out / "tables/my-notes.md": b"mine", out / "tables/data.csv": b"a,b",
            out / "figures/photo.png": b"png", out / "tables/old.md": b"earlier"}
    for path, data in mine.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    first = report(records, out)
    assert first.removed == []
    assert all(path.read_bytes() == data for path, data in mine.items())
    manifest = json.loads((out / MANIFEST).read_text())["files"]
    assert sorted(manifest) == sorted(p.relative_to(out).as_posix() for p in first.written)
    # An earlier report that wrote tables/old.md: the next one removes it, and nothing else.
    (out / MANIFEST).write_text(json.dumps({"files": manifest + ["tables/old.md", "../escape.md"]}))
    (tmp_path / "escape.md").write_text("outside")
    second = report(records, out)
    assert second.removed == [out / "tables/old.md"] and not (out / "tables/old.md").exists()
    assert (tmp_path / "escape.md").exists()
    assert all(path.read_bytes() == data for path, data in mine.items() if path.name != "old.md")


def test_an_interrupted_report_leaves_the_earlier_one_whole(records, tmp_path, monkeypatch):
    from vinebench.report import build

    out = tmp_path / "report"
    report(records, out)
    before = files_of(out)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(build, "_report_markdown", interrupted)  # the last file a report writes
    with pytest.raises(KeyboardInterrupt):
        report(records, out, ci=True)
    assert files_of(out) == before
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


def test_a_ctrl_c_while_a_report_is_moved_into_place_waits_for_the_whole_report(
        records, tmp_path, monkeypatch):
    from vinebench.report import build
    from vinebench.report.build import MANIFEST

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    out = tmp_path / "report"
    report(records, out)
    real = os.replace
    moved = []

    def replace(src, dst):
        if build.STAGE_PREFIX in str(src) and build.STAGE_PREFIX not in str(dst):
            if not moved:  # Ctrl-C as the first staged file is moved into place
                os.kill(os.getpid(), signal.SIGINT)
            moved.append(dst)
        return real(src, dst)
    monkeypatch.setattr(os, "replace", replace)
    try:
        with pytest.raises(KeyboardInterrupt):
            report(records, out, ci=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    listed = json.loads((out / MANIFEST).read_text())["files"]
    assert len(moved) == len(listed) > 10 and all((out / rel).is_file() for rel in listed)
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


# --- 7. a damaged scan file behind a warm descriptor cache ---------------------------------------

def test_a_changed_scan_file_is_refused_though_its_descriptors_are_cached(capsys, store, tmp_path):
    out = tmp_path / "out"
    args = (*RUN, "--method", "scan_context", "--data", store, "--out", out, "--overwrite", "always")
    assert cli(capsys, *args)[0] == 0  # the cache is warm now
    scan_file = sorted((store / "scans").glob("*.npy"))[0]
    good = scan_file.read_bytes()
    flip_a_byte(scan_file)
    code, _, err = cli(capsys, *args)
    one_line_error(code, err, str(scan_file), "changed since its scans were last checked",
                   "do not match their checksums", f"vinebench data verify {store}")
    scan_file.write_bytes(good)
    code, out_text, err = cli(capsys, *args)
    assert code == 0, err
    assert json.loads(results.record_path(out, "tempo-vine", PROTOCOL, "scan_context")
                      .read_text())["timings"]["scans_from_cache"] == 60


def test_an_unchanged_store_is_checked_once_and_then_only_looked_at(store):
    from vinebench.data.store import DatasetStore
    from vinebench.data.verified import check_unchanged

    assert len(check_unchanged(DatasetStore.open(store))) == 2
    assert check_unchanged(DatasetStore.open(store)) == []


# --- 8. strays in a store -------------------------------------------------------------------------

def test_a_folder_in_scans_and_a_user_file_survive_an_ingest_that_commits(capsys, tmp_path):
    from bagfixtures import write_recording

    out = tmp_path / "store"
    bag = write_recording(tmp_path / "trellis" / "run1", "mcap", "livox")
    ingest = ("data", "ingest", bag.path, "--dataset", "tempo-vine", "--sensor", "livox",
              "--out", out, "--quiet")
    assert cli(capsys, *ingest)[0] == 0
    (out / "scans" / "notes").mkdir()
    backup = out / "index-old-backup.csv"
    backup.write_text("mine")
    (out / "scans" / "README.txt").write_text("mine too")
    other = write_recording(tmp_path / "trellis" / "run2", "mcap", "livox")
    code, stdout, err = cli(capsys, "data", "ingest", other.path, "--dataset", "tempo-vine",
                            "--sensor", "livox", "--out", out, "--quiet")
    assert code == 0, err
    assert "ingested 1 run(s)" in stdout and "scans/notes is not a file the store wrote" in stdout
    assert backup.read_text() == "mine" and (out / "scans" / "notes").is_dir()
    assert (out / "scans" / "README.txt").read_text() == "mine too"
    assert len(list(out.glob("index-*.csv"))) == 2  # the committed one and the user's
    from vinebench.data.verify import verify_store

    assert verify_store(out).unreferenced == []  # none of these is the store's to remove


def test_the_clean_up_still_removes_what_the_store_wrote(tmp_path):
    root = make_store(tmp_path / "store", zone_runs(4))
    old_index = next(root.glob("index-*.csv"))
    killed = root / "scans" / ".aglie_trellis_2024-02-15_run1_livox.tmp-k1ll3d.npy"
    killed.write_bytes(b"partial")
    runs = [RunData(scan_rows("2024-02-15", "run1", zone_runs(3)[("2024-02-15", "run1")]),
                    [np.ones((5, 4), np.float32)] * 3)]
    strays: list[str] = []
    write_store(root, "tempo-vine", runs, strays=strays)
    assert strays == [] and not old_index.exists() and not killed.exists()


# --- 9. descriptor files that are not what they claim ---------------------------------------------

def precomputed(capsys, store, tmp_path, path):
    return cli(capsys, *RUN, "--method", "precomputed", "--similarity", "cosine", "--data", store,
               "--out", tmp_path / "out", "--descriptors", path)


def test_an_npz_with_a_member_that_is_not_an_array_is_refused(capsys, store, tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, ids=np.array(["a"]), descriptors=np.ones((1, 4)))
    with zipfile.ZipFile(path, "a") as z:
        z.writestr("notes.txt", "not an array")
    code, _, err = precomputed(capsys, store, tmp_path, path)
    one_line_error(code, err, str(path), "member 'notes.txt'", "not a numpy array")


def test_an_npz_with_ids_that_are_not_utf8_is_refused(capsys, store, tmp_path):
    path = tmp_path / "d.npz"
    np.savez(path, ids=np.array([b"\xff\xfe", b"ok"]), descriptors=np.ones((2, 4)))
    code, _, err = precomputed(capsys, store, tmp_path, path)
    one_line_error(code, err, str(path), "'ids' holds text that is not valid UTF-8")


def test_an_h5_with_ids_that_are_not_utf8_is_refused(capsys, store, tmp_path):
    import h5py

    path = tmp_path / "d.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("ids", data=np.array([b"\xff\xfe", b"ok"], dtype=object),
                         dtype=h5py.string_dtype("utf-8"))
        f.create_dataset("descriptors", data=np.ones((2, 4)))
    code, _, err = precomputed(capsys, store, tmp_path, path)
    one_line_error(code, err, str(path), "'ids' holds text that is not valid UTF-8")


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_a_corrupt_npz_is_refused(capsys, store, tmp_path, damage):
    path = tmp_path / "d.npz"
    np.savez(path, ids=np.array(["a"] * 1), descriptors=np.ones((1, 512)))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncated" else b"PK\x03\x04" + data[40:])
    code, _, err = precomputed(capsys, store, tmp_path, path)
    one_line_error(code, err, str(path), "not a readable .npz archive")


# --- 10. messages that point at the right fix ------------------------------------------------------

def test_report_warnings_name_records_as_the_report_labels_them(edited, monkeypatch):
    from vinebench.report.inputs import collect

    root = edited.parent.parent.parent
    sidecar = results.detail_files(edited)[0]
    sidecar.write_bytes(b"damaged")
    monkeypatch.chdir(root)
    (skipped,) = collect([Path(".")]).skipped
    label = f"{root.name}/tempo-vine/{PROTOCOL}/scan_context.json"
    assert skipped.source == label
    assert f"of record {label}" in skipped.reason
    assert f"detail file {root.name}/tempo-vine/{PROTOCOL}/{sidecar.name}" in skipped.reason


def synthetic_copy(tmp_path: Path) -> Path:
    root = tmp_path / "copy-of-twin"
    xy = zone_runs(4)[("2024-02-15", "run1")]
    write_store(root, "tempo-vine", [RunData(scan_rows("2024-02-15", "run1", xy),
                                             [np.ones((50, 4), np.float32) * i for i in range(4)])],
                synthetic=True)
    return root


def test_a_damaged_copy_of_a_twin_is_not_told_that_it_is_built_anew(tmp_path):
    from vinebench.data.store import DatasetStore

    root = synthetic_copy(tmp_path)
    flip_a_byte(next((root / "scans").glob("*.npy")))
    with pytest.raises(DataError) as exc:
        DatasetStore.open(root).cloud(3)
    assert "built anew" not in str(exc.value)
    assert f"replace {root} by a fresh copy of the twin" in str(exc.value)


def test_an_unreadable_scan_file_is_told_to_check_its_permissions(store, monkeypatch):
    from vinebench.data import store as store_module
    from vinebench.data.store import DatasetStore

    real = np.load

    def load(path, *args, **kwargs):
        if "scans" in str(path):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real(path, *args, **kwargs)
    monkeypatch.setattr(store_module.np, "load", load)
    with pytest.raises(DataError) as exc:
        DatasetStore.open(store)
    assert "check its permissions" in str(exc.value) and "re-create" not in str(exc.value)


def test_check_of_a_missing_results_folder_is_an_error_not_a_regression(capsys, tmp_path):
    code, _, err = cli(capsys, "check", "--results", tmp_path / "typo")
    one_line_error(code, err, f"--results {tmp_path / 'typo'} does not exist")


def test_a_corrupt_baseline_is_told_to_be_remade_by_the_check(tmp_path):
    from vinebench.regression import check
    from vinebench.regression.invariants import check_folder

    baselines = tmp_path / "results" / "regression"
    bad = baselines / "tempo-vine" / PROTOCOL / "scan_context.json"
    bad.parent.mkdir(parents=True)
    bad.write_text("{not json")
    (problem,) = check_folder(tmp_path / "results", {baselines: check.UPDATE})
    assert "vinebench check --update" in problem.message and "--overwrite" not in problem.message


def test_a_baseline_of_another_protocol_is_misplaced_not_drift(store, tmp_path):
    from vinebench.regression import check
    from vinebench.regression.grid import GridCell

    cell = GridCell("scan_context", PROTOCOL)
    root = tmp_path / "results"
    check.run_check(root, grid=(cell,), data={"tempo-vine": store}, quiet=True, update=True)
    baseline = check.baseline_path(root / "regression", "tempo-vine", cell)
    edit(baseline, lambda d: d["protocol"].update(name="tempo_livox_run2"))
    res = check.run_check(root, grid=(cell,), data={"tempo-vine": store}, quiet=True)
    assert res.moved == []
    assert any("protocol tempo_livox_run2, not of scan_context @ tempo_livox_zones" in u
               and "wrong place" in u for u in res.unmatched)


def test_an_export_that_fills_the_disk_names_its_folder(capsys, store, tmp_path, monkeypatch):
    from vinebench.interop import export

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(export, "_write_clouds", full)
    out = tmp_path / "export"
    code, _, err = cli(capsys, "export", "--protocol", PROTOCOL, "--data", store, "--format", "pnv",
                       "--out", out, "--quiet")
    one_line_error(code, err, f"cannot write the export {out}", "No space left", "free some space")
    assert not out.exists()


def test_export_to_a_file_says_it_is_a_file(capsys, store, tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("mine")
    code, _, err = cli(capsys, "export", "--protocol", PROTOCOL, "--data", store, "--format", "pnv",
                       "--out", target)
    one_line_error(code, err, f"--out {target} is a file, not a folder")
    assert target.read_text() == "mine"


def test_a_fingerprint_mismatch_says_where_the_digits_differ(store):
    from vinebench.data.store import DatasetStore

    meta = json.loads((store / "store.json").read_text())
    fingerprint = meta["fingerprint"]
    meta["fingerprint"] = fingerprint[:20] + ("0" if fingerprint[20] != "0" else "1") + fingerprint[21:]
    (store / "store.json").write_text(json.dumps(meta))
    with pytest.raises(DataError) as exc:
        DatasetStore.open(store)
    assert "differ from digit 21 on" in str(exc.value) and fingerprint in str(exc.value)


def test_data_verify_lists_a_damaged_index_once(store):
    from vinebench.data.verify import verify_store

    index = next(store.glob("index-*.csv"))
    index.write_bytes(b"\xff\xfe not an index")
    damaged = verify_store(store).damaged
    assert [d.file for d in damaged] == [str(index)]
    assert "does not match the fingerprint" in damaged[0].problem


def test_data_verify_tells_each_kind_of_store_its_own_fix(store, tmp_path):
    from vinebench.data.verify import verification_text, verify_store

    index = next(store.glob("index-*.csv"))
    index.write_bytes(b"\xff\xfe not an index")
    first = verification_text(verify_store(store)).splitlines()[0]
    assert first.endswith("restore the damaged index or store.json from a copy, or re-create "
                          "the store") and "re-ingest" not in first
    twin = synthetic_copy(tmp_path)
    flip_a_byte(next((twin / "scans").glob("*.npy")))
    first = verification_text(verify_store(twin)).splitlines()[0]
    assert first.endswith(f"replace {twin} by a fresh copy of the twin, or build one with "
                          "`vinebench data synth`") and "re-ingest" not in first


# --- 11. tests that send signals set the dispositions they rely on --------------------------------

def test_the_interrupt_tests_pass_when_sigint_is_inherited_as_ignored(tmp_path):
    def ignore_sigint():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(TESTS / "test_interrupts.py"), "-k", "held_block"],
                          preexec_fn=ignore_sigint, capture_output=True, text=True, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(TESTS)}, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:]
