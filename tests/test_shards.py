"""`vinebench suite run NAME --shard K/N` and `suite status NAME`: deterministic slices that keep a
model's cells together, run by separate processes into one results folder, and the state of each
cell (done, running while a process holds its record's lock, missing)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from vinebench import record_lock, results
from vinebench.errors import VinebenchError
from vinebench.shards import Shard, cell_groups, parse_shard, shard_cells, slices

REPO = Path(__file__).resolve().parent.parent


def test_shards_parse_as_k_of_n():
    assert parse_shard("2/4") == Shard(2, 4) and str(parse_shard(" 1 / 1 ")) == "1/1"
    for bad in ("0/4", "5/4", "2", "a/b", "1/0"):
        with pytest.raises(VinebenchError, match=f"--shard '{bad}': give K/N with 1 <= K <= N"):
            parse_shard(bad)


def test_cells_sharing_a_model_stay_in_one_slice_and_slices_are_balanced():
    cells = [("m", p) for p in "abcdef"]
    models = {"a": ["X"], "c": ["X", "Y"], "e": ["Y"], "b": [], "d": ["Z"], "f": []}
    groups = cell_groups(cells, lambda c: models[c[1]])
    assert [[c[1] for c in g] for g in groups] == [["a", "c", "e"], ["b"], ["d"], ["f"]]
    # a c e -> slice 1; b -> 2 (fewest); d -> 2 (1 < 3); f -> 2 (2 < 3)? no: 2 < 3, so slice 2
    assert [[c[1] for c in s] for s in slices(groups, 2)] == [["a", "c", "e"], ["b", "d", "f"]]
    assert [[c[1] for c in s] for s in slices(groups, 3)] == [["a", "c", "e"], ["b", "f"], ["d"]]
    # every cell in exactly one shard, in the suite's order, for any N
    for n in (1, 2, 3, 5, 8):
        parts = [shard_cells(cells, Shard(k, n), lambda c: models[c[1]]) for k in range(1, n + 1)]
        assert sorted(c for part in parts for c in part) == sorted(cells)
        assert all(part == sorted(part, key=cells.index) for part in parts)


@pytest.mark.integration
def test_a_learned_method_on_protocols_sharing_a_training_set_is_one_group(tiny_twins_cache, monkeypatch):
    """tempo_livox_run2 and tempo_livox_run2_months train on the same February scans: a network's
    cells on both would train one model, so they share a shard; Scan Context trains nothing."""
    from vinebench.protocols import suites
    from vinebench.suite import suite_cells, training_sets_of
    from vinebench.synth.presets import PRESETS

    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    monkeypatch.setitem(suites.SUITES, "mini", suites.Suite(
        "mini", "test grid", "none.csv", ("scan_context", "minkloc3dv2", "minkunext"),
        ("tempo_livox_run2", "tempo_livox_run2_months")))
    trainings = training_sets_of({}, PRESETS["tiny"])
    assert trainings(("scan_context", "tempo_livox_run2")) == []
    (february,) = trainings(("minkloc3dv2", "tempo_livox_run2"))
    assert set(trainings(("minkloc3dv2", "tempo_livox_run2_months"))) == {february}
    parts = [suite_cells("mini", [], Shard(k, 3), PRESETS["tiny"]) for k in (1, 2, 3)]
    assert sorted(c for p in parts for c in p) == sorted(suites.SUITES["mini"].cells())
    for method in ("minkloc3dv2", "minkunext"):
        (holder,) = [p for p in parts if (method, "tempo_livox_run2") in p]
        assert (method, "tempo_livox_run2_months") in holder
    assert parts == [suite_cells("mini", [], Shard(k, 3), PRESETS["tiny"]) for k in (1, 2, 3)]


MINI = """
import sys
from vinebench.cli import main
from vinebench.protocols import suites
suites.SUITES["mini"] = suites.Suite("mini", "test grid", "none.csv", ("scan_context", "random"),
                                     ("tempo_livox_run2", "tempo_velo_run2", "tempo_livox_oioo",
                                      "blt_oioo"))
sys.exit(main(sys.argv[1:]))
"""


def vinebench(script: Path, *args: str, cache: Path) -> subprocess.Popen:
    env = {**os.environ, "VINEBENCH_CACHE": str(cache), "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.Popen([sys.executable, str(script), *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.mark.integration
def test_two_processes_run_the_shards_of_a_suite_into_one_folder(tiny_twins_cache, tmp_path, monkeypatch):
    from vinebench.protocols import suites
    from vinebench.suite import suite_status

    script = tmp_path / "mini.py"
    script.write_text(textwrap.dedent(MINI))
    out = tmp_path / "shared"
    procs = [vinebench(script, "suite", "run", "mini", "--preset", "tiny", "--shard", f"{k}/2",
                       "--out", str(out), "--quiet", cache=tiny_twins_cache) for k in (1, 2)]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    ran = [[line.split()[:2] for line in o.splitlines() if " done " in f" {line} "]
           for o, _ in outputs]
    assert all(len(r) == 4 for r in ran)  # 8 cells, 4 a shard, no cell run twice
    assert {tuple(c) for c in ran[0]}.isdisjoint({tuple(c) for c in ran[1]})
    assert "shard 1/2: 4 of 8 cells" in outputs[0][0]

    monkeypatch.setitem(suites.SUITES, "mini", suites.Suite(
        "mini", "test grid", "none.csv", ("scan_context", "random"),
        ("tempo_livox_run2", "tempo_velo_run2", "tempo_livox_oioo", "blt_oioo")))
    states = suite_status("mini", out)
    assert [s.state for s in states] == ["done"] * 8
    for s in states:
        assert len(results.detail_files(s.path)) == 1 and s.record["method"]["spec"] == s.method
    assert not list(out.rglob("*.lock"))  # no lock file is left behind

    # a cell whose record a process is making is `running`, seen from another process
    cell = states[0].path
    with record_lock.writing(cell):
        status = vinebench(script, "suite", "status", "mini", "--out", str(out), cache=tiny_twins_cache)
        text, err = status.communicate(timeout=120)
    assert status.returncode == 0, err
    assert text.splitlines()[2].split()[:4] == ["scan_context", "tempo_livox_run2", "-", "running"]
    assert "7 done, 1 running, 0 missing of 8 records" in text
    cell.unlink()
    assert [s.state for s in suite_status("mini", out)][:2] == ["missing", "done"]


@pytest.mark.integration
def test_two_processes_training_one_model_train_it_once(tmp_path):
    """Two runs of a learned cell into separate folders but one model store: the second waits for
    the first's training and uses its model."""
    from trainfixtures import line_store

    data = line_store(tmp_path / "store")
    cache = tmp_path / "cache"
    args = ["-m", "vinebench", "run", "--method", "minkloc3dv2", "--protocol", "tempo_livox_zones",
            "--data", str(data), "--recipe", "smoke", "--epochs", "1", "--batch-size", "16",
            "--quiet", "--no-cache"]
    env = {**os.environ, "VINEBENCH_CACHE": str(cache), "PYTHONPATH": os.pathsep.join(sys.path)}
    procs = [subprocess.Popen([sys.executable, *args, "--out", str(tmp_path / f"out{k}")], env=env,
                              text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for k in (1, 2)]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    text = "\n".join(o + e for o, e in outputs)
    assert text.count("training minkloc3dv2 into") == 1 and "the kept model" in text
    a, b = (results.load(tmp_path / f"out{k}/tempo-vine/tempo_livox_zones/minkloc3dv2.json")
            for k in (1, 2))
    assert a["training"]["models"][0]["sha256"] == b["training"]["models"][0]["sha256"]
    assert not list((cache / "models").rglob("*.lock"))
