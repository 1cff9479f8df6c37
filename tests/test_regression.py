"""`vinebench check`: the regression grid against its baselines, and the invariants of the records.

`test_the_regression_grid_matches_its_baselines` is the check itself on the tiny twins: it runs in
CI (about five minutes on two cores). The others use hand-made records and a one-cell grid of
Scan Context on a small store.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vinebench import results
from vinebench.provenance import cpu
from vinebench.regression import check
from vinebench.regression.grid import GRID, GridCell
from vinebench.regression.invariants import check_folder, record_problems
from vinebench.registry import protocol

from report_records import M, record, save, zone_record

REPO = Path(__file__).resolve().parent.parent
CELL = GridCell("scan_context", "tempo_livox_zones")


@pytest.mark.integration
def test_committed_records_hold_the_invariants():
    problems = check_folder(REPO / "results", {REPO / "results/regression": check.UPDATE})
    assert problems == [], "\n".join(map(str, problems))


@pytest.mark.integration
def test_the_regression_grid_matches_its_baselines(tiny_twins_cache, monkeypatch):
    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    res = check.run_check(REPO / "results", quiet=True)
    moved = "\n".join(f"{m.cell} {m.metric}: {m.old} -> {m.new}" for m in res.moved)
    assert res.ok, "\n".join(res.other_twin + res.unmatched + [moved] + list(map(str, res.problems)))
    assert len(res.cells) == len(GRID)


def current(rec: dict) -> dict:
    """The record with today's hash of its protocol (report_records uses a made-up one)."""
    rec["protocol"]["hash"] = protocol(rec["protocol"]["name"]).hash()
    return rec


def test_a_sound_record_has_no_problem(tmp_path):
    save(tmp_path, current(zone_record()))
    assert check_folder(tmp_path) == []


@pytest.mark.parametrize("damage, message", [
    (lambda r: r["recall_at"].__setitem__(3, 10.0), "recall_at must not decrease with N"),
    # summary numbers that their pairs do not give are refused by the detail check first
    (lambda r: r.__setitem__("recall_at_1pct", 60.0),
     "the record recall_at_1pct: stored 60, its per-query ranks give 87.5"),
    (lambda r: r.__setitem__("queries_evaluated", 9),
     "the record queries_evaluated: stored 9, its per-query ranks give 8"),
    (lambda r: r["splits"][0].__setitem__("queries_skipped", 2),
     "split 'tempo_livox_zones' queries_skipped: stored 2, its per-query ranks give 0"),
    (lambda r: r["provenance"].pop("torch"), "provenance lacks torch"),
    (lambda r: r["provenance"]["git"].__setitem__("commit", None), "provenance lacks git.commit"),
    (lambda r: r.__setitem__("schema_version", 7), "schema_version 7"),
])
def test_each_invariant_fails_on_a_record_that_breaks_it(tmp_path, damage, message):
    path = save(tmp_path, current(zone_record()))
    doc = json.loads(path.read_text())
    damage(doc)
    path.write_text(json.dumps(doc))
    problems = check_folder(tmp_path)
    assert {p.path for p in problems} == {path}
    assert any(message in p.message for p in problems), problems


def test_a_pair_whose_ranks_are_not_its_queries_is_a_problem():
    rec = current(zone_record())
    rec["splits"][0]["pairs"][0]["queries_evaluated"] = 5
    assert "pair 'run1 <- run2': 4 ranks for 5 evaluated queries" in record_problems(rec, Path("x.json"))


def test_a_stale_record_is_named_with_how_to_refresh_it(tmp_path):
    rec = zone_record(synthetic=True)
    rec["dataset"]["source"] = {"preset": "default", "seed": 0}
    path = save(tmp_path / "results", rec)
    (problem,) = check_folder(tmp_path / "results")
    today = protocol("tempo_livox_zones").hash()
    assert problem.path == path
    assert problem.message == (
        f"stale: protocol tempo_livox_zones changed since the record was made (hash {'p' * 16}, "
        f"today {today}): refresh it with `vinebench run --method scan_context --protocol "
        f"tempo_livox_zones --preset default --out {tmp_path / 'results'} --overwrite always`")
    # a regression baseline is refreshed by the check
    base = save(tmp_path / "results/regression", zone_record())
    problems = {p.path: p.message for p in
                check_folder(tmp_path / "results", {tmp_path / "results/regression": check.UPDATE})}
    assert problems[base].endswith("refresh it with `vinebench check --update`")
    assert problems[path] == problem.message


def test_a_bench_output_is_not_a_record_problem(tmp_path):
    from report_records import latency_doc

    latency_doc(tmp_path / "bench/latency.json")
    (tmp_path / "junk.json").write_text("{}")
    (problem,) = check_folder(tmp_path)
    assert problem.path == tmp_path / "junk.json" and "not a result record" in problem.message


# --- the check on a one-cell grid -------------------------------------------------------------

def mini_check(zone_store, root: Path, **kw) -> check.CheckResult:
    return check.run_check(root, grid=(CELL,), data={"tempo-vine": zone_store}, quiet=True, **kw)


def baseline(root: Path) -> Path:
    return results.record_path(root / "regression", "tempo-vine", "tempo_livox_zones", "scan_context")


def edit(path: Path, change) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc, indent=1))


def test_update_makes_the_baselines_and_the_check_then_passes(zone_store, tmp_path):
    root = tmp_path / "results"
    first = mini_check(zone_store, root)
    assert not first.ok and first.unmatched == [f"no baselines in {root / 'regression'}: make them "
                                                "with `vinebench check --update`"]
    assert first.cells == {}  # nothing to compare with: the grid is not run
    made = mini_check(zone_store, root, update=True)
    assert made.written == [baseline(root)] and made.ok
    again = mini_check(zone_store, root)
    assert again.ok and again.moved == [] and list(again.cells) == [CELL.name]
    old, new, _ = again.cells[CELL.name]
    assert old["recall_at"] == new["recall_at"]
    # an update with nothing changed rewrites nothing
    assert mini_check(zone_store, root, update=True).written == []


def drift(path: Path) -> dict:
    """Make the baseline at `path` the record of a run whose first query is no longer found: its
    numbers as its ranks give them, so that it loads (an edited number alone is refused)."""
    from vinebench.eval.metrics import MISS, from_first_hit
    from vinebench.record_numbers import recomputed

    rec = results.load(path)
    pair = rec["splits"][0]["pairs"][0]
    pair["first_hit"][0] = MISS
    ranks = from_first_hit(pair["label"], pair["first_hit"], pair["n_database"], pair["queries_skipped"])
    pair.update(recall_at=ranks.recall_at, recall_at_1pct=ranks.recall_at_1pct, mrr=ranks.mrr)
    for _, stored, numbers in list(recomputed(rec)):
        stored.update(numbers)
    results.save(path, rec)
    return results.load(path)


def test_a_moved_cell_fails_with_old_new_and_difference_and_nothing_is_rewritten(zone_store, tmp_path):
    root = tmp_path / "results"
    mini_check(zone_store, root, update=True)
    path = baseline(root)
    true = results.load(path)
    old = drift(path)
    assert old["recall_at"][0] < true["recall_at"][0]
    before = path.read_bytes()
    res = mini_check(zone_store, root)
    assert not res.ok
    assert ("R@1", old["recall_at"][0], true["recall_at"][0]) in [(m.metric, m.old, m.new) for m in res.moved]
    moved = next(m for m in res.moved if m.metric == "R@1")
    assert moved.difference == pytest.approx(true["recall_at"][0] - old["recall_at"][0])
    assert moved.tolerance == 0.1
    assert path.read_bytes() == before
    # within the tolerance is no move
    near = {**true, "recall_at": [true["recall_at"][0] - 0.09, *true["recall_at"][1:]]}
    assert check.compare(CELL, near, true) == []
    assert [m.metric for m in check.compare(CELL, {**near, "recall_at": [
        true["recall_at"][0] - 0.5, *true["recall_at"][1:]]}, true)] == ["R@1"]
    # --update writes the one that differs
    assert mini_check(zone_store, root, update=True).written == [path]
    assert results.load(path)["recall_at"] == true["recall_at"]


def test_a_baseline_whose_numbers_were_edited_is_remade_not_compared(zone_store, tmp_path):
    root = tmp_path / "results"
    mini_check(zone_store, root, update=True)
    edit(baseline(root), lambda d: d["recall_at"].__setitem__(0, d["recall_at"][0] - 0.5))
    res = mini_check(zone_store, root)
    assert not res.ok and res.moved == [] and res.unmatched == []
    (problem,) = res.problems
    assert problem.path == baseline(root) and "disagree with its per-query detail" in problem.message
    assert "remake it with `vinebench check --update`" in problem.message


def test_baselines_of_another_twin_say_so_instead_of_listing_cells(zone_store, tmp_path):
    root = tmp_path / "results"
    mini_check(zone_store, root, update=True)
    edit(baseline(root), lambda d: (d["dataset"].__setitem__("fingerprint", "0123456789abcdef" * 2),
                                    d["dataset"]["source"].__setitem__("version", 0)))
    res = mini_check(zone_store, root)
    assert not res.ok and res.moved == [] and res.cells == {} and res.unmatched == []
    (message,) = res.other_twin
    assert message.startswith(f"the baselines of tempo-vine (livox) in {root / 'regression'} were made on "
                              "another tiny twin (fingerprint 0123456789abcdef0123456789abcdef, "
                              "generator version 0) than "
                              "this vinebench builds (fingerprint ")
    assert message.endswith(f"refresh them with `vinebench check --update` and commit {root / 'regression'}")
    assert mini_check(zone_store, root, update=True).written == [baseline(root)]
    assert mini_check(zone_store, root).ok


def test_a_fingerprint_from_another_processor_is_a_note_and_the_cells_are_compared(zone_store, tmp_path):
    root = tmp_path / "results"
    mini_check(zone_store, root, update=True)
    edit(baseline(root), lambda d: (d["dataset"].__setitem__("fingerprint", "0123456789abcdef" * 2),
                                    d["provenance"].__setitem__("cpu", "Another CPU (flags 00000000)")))
    res = mini_check(zone_store, root)
    assert res.ok and res.other_twin == [] and list(res.cells) == [CELL.name]
    (note,) = res.notes
    assert note.startswith("the baselines of tempo-vine (livox) were made on another processor (fingerprint "
                           "0123456789ab on Another CPU (flags 00000000)); the tiny twin of the same "
                           "generator version ")
    # the same fingerprint change on this processor is another twin
    edit(baseline(root), lambda d: d["provenance"].__setitem__("cpu", cpu()))
    res = mini_check(zone_store, root)
    assert not res.ok and res.notes == [] and res.cells == {}
    assert ("were made on another tiny twin (fingerprint 0123456789abcdef0123456789abcdef, "
            "generator version") in res.other_twin[0]


def test_a_learned_cell_from_another_processor_is_held_to_the_cross_processor_tolerance():
    cell = GridCell("minkloc3dv2", "blt_zones")
    def rec(kind, processor, r1):
        return {"method": {"kind": kind}, "provenance": {"cpu": processor}, "recall_at": [r1] * 25,
                "recall_at_1pct": r1, "queries_evaluated": 20, "queries_skipped": 0}
    assert check.tolerance(cell, rec("learned", "A", 10), rec("learned", "A", 10)) == cell.tolerance
    for other in ("B", None):
        assert check.tolerance(cell, rec("learned", other, 10), rec("learned", "A", 10)) == 15.0
    assert check.tolerance(cell, rec("handcrafted", "B", 10), rec("handcrafted", "A", 10)) == cell.tolerance
    assert check.compare(cell, rec("learned", "B", 10), rec("learned", "A", 25)) == []
    (moved, *_) = check.compare(cell, rec("learned", "B", 10), rec("learned", "A", 25.5))
    assert (moved.metric, moved.tolerance) == ("R@1", 15.0)
    assert [m.metric for m in check.compare(cell, rec("learned", "A", 10), rec("learned", "A", 10.5))][0] == "R@1"


def test_a_baseline_of_no_grid_cell_fails_and_update_removes_it(zone_store, tmp_path):
    root = tmp_path / "results"
    mini_check(zone_store, root, update=True)
    extra = save(root / "regression", current(record("random", "tempo_livox_zones", {
        "tempo_livox_zones": [("a", [0, M], 250)]}, fingerprint=results.load(baseline(root))["dataset"]["fingerprint"])))
    res = mini_check(zone_store, root)
    assert res.unmatched == [f"{extra}: the baseline of no cell of the grid"]
    assert mini_check(zone_store, root, update=True).removed == [extra]
    assert not extra.exists() and results.detail_files(extra) == []


def test_the_command_prints_the_moved_table_and_exits_1(zone_store, tmp_path, monkeypatch, capsys):
    from vinebench.cli import main

    root = tmp_path / "results"
    real = check.run_check
    monkeypatch.setattr(check, "run_check", lambda folder, **kw: real(
        folder, grid=(CELL,), data={"tempo-vine": zone_store}, **kw))
    assert main(["check", "--update", "--quiet", "--results", str(root)]) == 0
    assert f"wrote {baseline(root)}" in capsys.readouterr().out
    true, old = results.load(baseline(root)), drift(baseline(root))
    assert main(["check", "--quiet", "--results", str(root)]) == 1
    out, err = capsys.readouterr()
    assert "1 cells moved from their baselines (nothing was rewritten" in err
    row = next(line for line in err.splitlines() if line.startswith("scan_context @ tempo_livox_zones"))
    assert row.split()[3:5] == ["R@1", f"{old['recall_at'][0]:+.2f}"]  # the metric, its old value
    assert true["recall_at"][0] > old["recall_at"][0]
    assert "vinebench check: FAILED" in out


def test_a_cell_departing_from_the_defaults_must_say_why():
    with pytest.raises(ValueError, match="without saying why"):
        GridCell("scan_context", "blt_zones", tolerance=1.0)
    assert all(c.why for c in GRID if c.tolerance != 0.1 or c.epochs or c.batch_size)


def test_the_report_leaves_the_baselines_out(tmp_path):
    from vinebench.report.inputs import collect

    save(tmp_path / "results", zone_record())
    save(tmp_path / "results/regression", zone_record("random"))
    assert [e.spec for e in collect([tmp_path / "results"]).entries] == ["scan_context"]
