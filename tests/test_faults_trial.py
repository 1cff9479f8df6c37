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
    one_line_error(code, err, str(path), "another --data store", str(store), str(other),
                   "--overwrite never keeps it")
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
