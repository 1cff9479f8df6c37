"""The report's seed spread and budget study, from hand-made records with known numbers."""

from __future__ import annotations

from pathlib import Path

import pytest

from vinebench import results
from vinebench.report.budget import budget, figure_name, plan_clouds, points, trend
from vinebench.report.build import build_report
from vinebench.report.inputs import collect
from vinebench.report.seeds import seed_groups, seeds

from report_records import M, record

N_QUERIES = 400


def learned(spec: str, protocol: str, r1: float, seed: int = 42, epochs: int = 3,
            clouds: int | None = None) -> dict:
    """A cpu-trained record whose Recall@1 is r1 % of N_QUERIES queries (the rest missed)."""
    hits = round(r1 * N_QUERIES / 100)
    rec = record(spec, protocol, {protocol: [("run1 <- run2", [0] * hits + [M] * (N_QUERIES - hits),
                                              250)]}, learned=True)
    settings = {"epochs": epochs, "batch_size": 256, "max_batches": 5, "schedule": {"milestones": [2]}}
    rec["training"] = {"recipe": "cpu", "seed": seed, "models": [],
                       "plan": {"recipe": "cpu", "method": spec, "seed": seed, "settings": settings},
                       **({"clouds_seen": clouds} if clouds is not None else {})}
    return rec


def save(root: Path, rec: dict, tag: str = "") -> None:
    results.save(results.record_path(root, rec["dataset"]["name"], rec["protocol"]["name"],
                                     rec["method"]["spec"] + tag), rec)


def test_seed_spread_and_which_gaps_are_differences(tmp_path):
    root = tmp_path / "results"
    for seed, vine, mink, vine_t, mink_t in ((42, 60, 40, 50, 50), (7, 62, 41, 51, 50),
                                              (1234, 61, 39, 52, 50)):
        tag = "" if seed == 42 else f"-seed{seed}"
        save(root, learned("minkunext_vine", "blt_zones", vine, seed), tag)
        save(root, learned("minkunext", "blt_zones", mink, seed), tag)
        save(root, learned("minkunext_vine", "tempo_livox_zones", vine_t, seed), tag)
        save(root, learned("minkunext", "tempo_livox_zones", mink_t, seed), tag)
    save(root, learned("minkunext", "blt_zones", 70, 42, epochs=6), "-epochs6")  # not a seed
    inputs = collect([root])
    groups = {(g.spec, g.protocol): g for g in seed_groups(inputs)}
    assert set(groups) == {(m, p) for m in ("minkunext_vine", "minkunext")
                           for p in ("blt_zones", "tempo_livox_zones")}
    vine = groups[("minkunext_vine", "blt_zones")]
    assert vine.seeds == (7, 42, 1234) and vine.mean("r1") == pytest.approx(61.0)
    assert vine.spread("r1") == pytest.approx(2.0)
    table = seeds(inputs, ci=False)
    rows = {(r["method"], r["protocol"]): r for r in table.rows}
    blt = rows[("minkunext_vine", "blt_zones")]
    assert (blt["r1_min"], blt["r1_max"]) == (pytest.approx(60.0), pytest.approx(62.0))
    assert blt["r1_gap"] == pytest.approx(21.0) and blt["r1_verdict"] == "difference"
    # a 1-point gap within a 2-point seed range is not a difference
    tempo = rows[("minkunext_vine", "tempo_livox_zones")]
    assert tempo["r1_gap"] == pytest.approx(1.0) and tempo["r1_verdict"] == "within seed spread"


def test_a_gap_inside_the_bootstrap_interval_is_not_a_difference(tmp_path):
    root = tmp_path / "results"
    for seed, vine, mink in ((42, 60, 55), (7, 60.25, 55)):
        tag = "" if seed == 42 else f"-seed{seed}"
        save(root, learned("minkunext_vine", "blt_zones", vine, seed), tag)
        save(root, learned("minkunext", "blt_zones", mink, seed), tag)
    rows = seeds(collect([root]), ci=False).rows
    # 5 points apart, seeds 0.25 apart, but 400 queries give each a ~4.8-point half-width
    assert {r["r1_verdict"] for r in rows} == {"within bootstrap interval"}


def test_the_budget_study_draws_the_points_and_says_how_the_gap_moves(tmp_path):
    root = tmp_path / "results"
    for epochs, vine, mink in ((3, 30, 35), (6, 40, 40), (12, 50, 42)):
        tag = "" if epochs == 3 else f"-epochs{epochs}"
        save(root, learned("minkunext_vine", "blt_zones", vine, epochs=epochs,
                           clouds=1280 * epochs), tag)
        save(root, learned("minkunext", "blt_zones", mink, epochs=epochs,
                           clouds=1280 * epochs if epochs > 3 else None), tag)
    inputs = collect([root])
    found = points(inputs)
    assert [p.clouds for p in found["minkunext_vine"]] == [3840, 7680, 15360]
    # the record without a count: 3 epochs x min(10 training scans, 5 x 256) = 30 clouds
    assert found["minkunext"][0].clouds == 30 and found["minkunext"][0].estimated
    assert trend(found) == ("From 3 to 12 epochs the Recall@1 gap of minkunext_vine over minkunext "
                            "flips: -5.00 to +8.00 points.")
    notes = " ".join(budget(inputs, False).notes)
    assert "200 epochs over the cell's training scans = 2,000 clouds" in notes
    assert "waits for" not in notes
    report = build_report([root], tmp_path / "reports", only=["budget"], formats=("md", "png", "pdf"))
    written = {p.name for p in report.written}
    assert {f"{figure_name()}.png", f"{figure_name()}.pdf"} <= written
    assert figure_name() == "budget-blt_zones"


def test_without_budget_records_the_report_names_what_it_waits_for(tmp_path):
    root = tmp_path / "results"
    save(root, learned("minkunext_vine", "blt_zones", 30))
    report = build_report([root], tmp_path / "reports", only=["budget"], formats=("md", "png"))
    assert not any(p.suffix == ".png" for p in report.written)
    text = (tmp_path / "reports/report.md").read_text()
    assert "figures/budget-blt_zones.png waits for the records" in text
    assert "blt/blt_zones/minkunext_vine-epochs6.json" in text
    assert "blt/blt_zones/minkunext_vine.json" not in text  # that one is there
    assert "blt/blt_zones/minkunext.json" in text
    # and the summary's list of figures not drawn yet names it with the same records
    (waiting,) = [line for line in text.splitlines() if line.startswith("- `budget-blt_zones")]
    assert "blt/blt_zones/minkunext_vine-epochs6.json" in waiting and "suite run budget_blt" in waiting


def test_a_quadruplet_plan_draws_every_tuples_clouds_up_to_its_cap():
    settings = {"epochs": 3, "batch_size": 88, "max_batches": 4,
                "quadruplets": {"positives": 2, "negatives": 18}}
    # capped: 4 batches of 88 clouds an epoch; uncapped: 1,000 tuples of 2 + 2 + 18 clouds
    assert plan_clouds(settings, 1000) == 3 * 4 * 88
    assert plan_clouds(settings, 1000, capped=False) == 3 * 1000 * 22
    assert plan_clouds({"epochs": 2, "batch_size": 256, "max_batches": None}, 1000) == 2000


def test_a_cell_trained_with_several_seeds_shows_its_spread_beside_the_interval(tmp_path):
    from vinebench.report.leaderboard import leaderboard
    from vinebench.report.tables import TABLES

    root = tmp_path / "results"
    recall = {42: 60.0, 7: 62.5, 1234: 61.0}  # R@1 = R@1%: every hit is the first retrieved
    for seed, r1 in recall.items():
        save(root, learned("minkunext", "blt_zones", r1, seed), "" if seed == 42 else f"-seed{seed}")
    save(root, learned("minkunext_vine", "blt_zones", 50.0))
    inputs = collect([root])
    expected = (f"seed spread R@1% {min(recall.values()):.2f} to {max(recall.values()):.2f} over "
                "seeds 7, 42, 1234 (seeds table)")
    table = TABLES["backbones"](inputs, True)
    notes = {(r["method"], r["record"]): r["notes"] for r in table.rows if r["record"]}
    # the cell's own record stands in the table, with the spread of all three beside it
    assert [expected in n for (m, _), n in notes.items() if m == "minkunext"] == [True]
    assert not any("seed spread" in n for (m, _), n in notes.items() if m == "minkunext_vine")
    (ci_note,) = [n for n in table.notes if n.startswith("95% CI")]
    assert "training seeds" in ci_note and "seeds table" in ci_note
    board = {r["record"]: r["notes"] for r in leaderboard(inputs, True).rows}
    assert sum(n.endswith(expected) for n in board.values()) == 3


def test_the_backbone_table_shows_a_cells_own_record_and_not_its_seed_or_budget_variants(tmp_path):
    from vinebench.report.tables import backbones

    root = tmp_path / "results"
    save(root, learned("minkunext_vine", "blt_zones", 60))
    save(root, learned("minkunext_vine", "blt_zones", 50, seed=7), "-seed7")
    save(root, learned("minkunext_vine", "blt_zones", 70, epochs=6), "-epochs6")
    save(root, learned("minkunext", "blt_zones", 40, seed=7), "-seed7")  # no record of its own
    inputs = collect([root])
    assert sorted(e.variant for e in inputs.entries) == ["", "-epochs6", "-seed7", "-seed7"]
    rows = [r for r in backbones(inputs, ci=False).rows if r["dataset"] == "BLT"
            and r["method"] in ("minkunext_vine", "minkunext")]
    ours = {r["method"]: r["r1"] for r in rows if r["r1"] is not None}
    assert len([r for r in rows if r["method"] == "minkunext_vine"]) == 1
    assert ours == {"minkunext_vine": pytest.approx(60.0), "minkunext": pytest.approx(40.0)}
