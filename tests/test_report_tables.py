"""The report's tables from hand-made records with known numbers: exact cells, missing cells,
labels, duplicates, bad files, one aggregation for every table and the leaderboard."""

import json

import pytest

from report_records import M, record, save, save_schema1, zone_record
from vinebench.cli import main
from vinebench.report import PARTS, aggregate
from vinebench.report.build import build_report
from vinebench.report.inputs import collect
from vinebench.report.leaderboard import leaderboard
from vinebench.report.render import csv_text, markdown
from vinebench.report.tables import TABLES


def rows_of(table, **match):
    return [r for r in table.rows if all(r.get(k) == v for k, v in match.items())]


def test_backbone_cells_are_the_records_numbers_beside_the_papers(tmp_path):
    save(tmp_path / "results", zone_record())
    table = TABLES["backbones"](collect([tmp_path / "results"]), False)
    (row,) = rows_of(table, method="scan_context", dataset="TEMPO-VINE Livox")
    assert row["r1"] == 75.0 and row["r1pct"] == 87.5
    assert row["r1_paper"] == 4.07 and row["r1pct_paper"] == 23.05
    assert row["r1_delta"] == pytest.approx(70.93) and row["r1pct_delta"] == pytest.approx(64.45)
    assert row["record"] == "#1" and row["notes"] == ""
    line = next(l for l in markdown(table).splitlines() if "scan_context" in l and "Livox" in l)
    assert [c.strip() for c in line.split("|")[3:9]] == ["87.50", "23.05", "+64.45", "75.00", "4.07", "+70.93"]
    assert "scan_context,TEMPO-VINE Livox,87.50,23.05,64.45,75.00,4.07,70.93,#1," in csv_text(table)


def test_missing_cells_are_shown_missing_never_filled(tmp_path):
    save(tmp_path / "results", zone_record())
    table = TABLES["backbones"](collect([tmp_path / "results"]), False)
    assert len(table.rows) == 21  # the paper's 7 methods x 3 datasets, one row each
    (blt,) = rows_of(table, method="scan_context", dataset="BLT")
    assert blt["r1"] is None and blt["r1pct"] is None and blt["r1_paper"] == 40.01
    assert blt["r1_delta"] is None and blt["record"] is None and blt["notes"] == "no record"
    (pnv,) = rows_of(table, method="pointnetvlad", dataset="BLT")
    assert pnv["r1_paper"] is None and pnv["r1pct_paper"] == 47.97  # the paper gives no R@1
    line = next(l for l in markdown(table).splitlines() if "pointnetvlad" in l and "BLT" in l)
    assert [c.strip() for c in line.split("|")[3:11]] == ["—", "47.97", "—", "—", "—", "—", "—",
                                                         "no record"]
    assert ",BLT,,79.84,,,40.01,,,no record" in csv_text(table)


def test_dimensionality_design_and_prefix_cells_come_from_their_splits(tmp_path):
    root = tmp_path / "results"
    months = {"february": [("f", [0, 0], 100)], "may": [("m", [0, 5], 100)],
              "june_last": [("j", [M, 5], 100)]}
    save(root, record("minkunext+dim64", "tempo_livox_run2_months", months))
    save(root, record("minkunext_vine+design9", "tempo_livox_run2", {"february": [("f", [0, 1, 2, 3], 100)]}))
    save(root, record("minkunext_vine", "tempo_livox_run2_months",
                      {k: [(l, r, n, {64: [0, 0], 192: r})] for k, [(l, r, n)] in months.items()},
                      nested=(64, 192)))
    inputs = collect([root])
    dims = TABLES["dimensionality"](inputs, False)
    (may,) = rows_of(dims, dims=64, tested_on="may")
    assert may["r1"] == 50.0 and may["r1pct"] == 50.0 and may["r1_paper"] == 24.73
    assert rows_of(dims, dims=512, tested_on="may")[0]["r1"] is None  # minkunext: no record
    (nine,) = rows_of(TABLES["design"](inputs, False), id=9)
    assert nine["r1"] == 25.0 and nine["r1_paper"] == 67.77 and nine["loss"] == "Matryoshka"
    assert nine["notes"] == "recipe unknown"
    prefixes = TABLES["prefixes"](inputs, False)
    assert rows_of(prefixes, dims=64, tested_on="june_last")[0]["r1"] == 100.0
    (full,) = rows_of(prefixes, dims=192, tested_on="june_last")
    assert full["r1"] == 0.0 and full["r1pct"] == 0.0 and full["r1_paper"] == 26.71


def test_season_tables_read_the_matrix_cells_and_label_other_methods(tmp_path):
    root = tmp_path / "results"
    labels = ["february", "march", "may", "june_last", "september"]
    cells = {f"{a}->{b}": [(f"{a}->{b}", [0] if a == b else [M], 50)] for a in labels for b in labels}
    save(root, record("minkunext_vine", "tempo_livox_months", cells, recipe="cpu"))
    save(root, record("scan_context", "tempo_livox_months", cells, synthetic=True))
    table = TABLES["months"](collect([root]), False)
    assert len(table.rows) == 50
    (cell,) = rows_of(table, method="minkunext_vine", trained_on="may", tested_on="may")
    assert cell["r1"] == 100.0 and cell["r1_paper"] == 28.54 and cell["notes"] == "recipe cpu"
    (other,) = rows_of(table, method="scan_context", trained_on="may", tested_on="march")
    assert other["r1"] == 0.0 and other["r1_paper"] is None and other["notes"] == "synthetic twin"
    packages = TABLES["packages"](collect([root]), False)
    assert len(packages.rows) == 9 and all(r["r1"] is None for r in packages.rows)


def test_recipe_read_from_method_or_training_and_unknown_labelled(tmp_path):
    root = tmp_path / "results"
    save(root, zone_record("minkunext", recipe="paper"))
    save(root, zone_record("minkunext_vine", recipe="cpu", recipe_in="training"))
    save(root, zone_record("minkloc3dv2"))
    notes = {r["method"]: r["notes"] for r in TABLES["backbones"](collect([root]), False).rows
             if r["dataset"] == "TEMPO-VINE Livox"}
    assert notes["minkunext"] == "" and notes["minkunext_vine"] == "recipe cpu"
    assert notes["minkloc3dv2"] == "recipe unknown" and notes["scan_context"] == "no record"


def test_every_table_and_the_leaderboard_agree_with_the_one_aggregation(tmp_path):
    root = tmp_path / "results"
    rec = zone_record()
    save(root, rec)
    seasonal = record("minkunext_vine", "tempo_livox_packages",
                      {f"{a}->{b}": [("p", [0, 3, M], 300)] for a in ("early", "mid", "late")
                       for b in ("early", "mid", "late")})
    save(root, seasonal)
    inputs = collect([root])
    whole = aggregate.estimate(rec)
    assert list(whole.recall_at) == rec["recall_at"] and whole.r1pct == rec["recall_at_1pct"]
    assert whole.mrr == rec["mrr"] and whole.queries == rec["queries_evaluated"]
    split = aggregate.estimate(seasonal, "mid->late")
    assert split.r1pct == seasonal["splits"][5]["recall_at_1pct"]
    board = {r["method"]: r for r in leaderboard(inputs, False).rows}
    backbone = rows_of(TABLES["backbones"](inputs, False), method="scan_context",
                       dataset="TEMPO-VINE Livox")[0]
    assert board["scan_context"]["r1"] == backbone["r1"] == whole.r1
    assert board["scan_context"]["r1pct"] == backbone["r1pct"] == whole.r1pct
    pkg = rows_of(TABLES["packages"](inputs, False), trained_on="mid", tested_on="late")[0]
    assert pkg["r1pct"] == split.r1pct and board["minkunext_vine"]["r1"] == seasonal["recall_at"][0]


def test_two_records_of_one_cell_are_both_shown_and_told_apart(tmp_path):
    save(tmp_path / "results", zone_record())
    save(tmp_path / "runs", zone_record(synthetic=True, fingerprint="a" * 32))
    inputs = collect([tmp_path / "results", tmp_path / "runs"])
    rows = rows_of(TABLES["backbones"](inputs, False), method="scan_context", dataset="TEMPO-VINE Livox")
    assert [(r["record"], r["notes"]) for r in rows] == [("#1", ""), ("#2", "synthetic twin")]
    sources = [r["source"] for r in TABLES["records"](inputs, False).rows]
    assert sources == ["results/tempo-vine/tempo_livox_zones/scan_context.json",
                       "runs/tempo-vine/tempo_livox_zones/scan_context.json"]
    assert [r["record"] for r in leaderboard(inputs, False).rows] == ["#1", "#2"]


def test_bad_files_are_skipped_by_name_and_the_report_goes_on(tmp_path, capsys):
    root = tmp_path / "results"
    save(root, zone_record())
    (root / "broken.json").write_text("{\"schema_version\": 2,")
    (root / "notes").mkdir()
    (root / "notes" / "foreign.json").write_text(json.dumps({"hello": "world"}))
    damaged = save(root, zone_record("random"))
    next(damaged.parent.glob("random.detail-*")).write_bytes(b"not gzip")
    (root / "bench").mkdir()
    (root / "bench" / "latency.json").write_text(json.dumps({"benchmark": "latency", "rows": [{}]}))
    code = main(["report", "--results", str(root), "--out", str(tmp_path / "out"),
                 "--format", "md,csv"])
    err = capsys.readouterr().err
    assert code == 0 and (tmp_path / "out" / "tables" / "backbones.md").exists()
    for name in ("results/broken.json", "results/notes/foreign.json",
                 "results/tempo-vine/tempo_livox_zones/random.json", "results/bench/latency.json"):
        assert f"vinebench: warning: skipped {name}: " in err
    assert "is not valid JSON" in err and "foreign.json: not a result record" in err and "damaged" in err
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Files skipped" in report and "`results/notes/foreign.json`" in report
    assert str(tmp_path) not in report


def test_intervals_are_seeded_reproducible_and_note_schema_1(tmp_path):
    rec = zone_record()
    a, b = aggregate.estimate(rec, ci=True), aggregate.estimate(rec, ci=True)
    assert a.ci == b.ci and a.ci["r1"].lo <= a.r1 <= a.ci["r1"].hi
    save(tmp_path / "results", rec)
    save_schema1(tmp_path / "old", zone_record("random"))
    inputs = collect([tmp_path / "results", tmp_path / "old"])
    rows = {r["method"]: r for r in TABLES["backbones"](inputs, True).rows
            if r["dataset"] == "TEMPO-VINE Livox"}
    assert rows["scan_context"]["r1_ci"] == a.ci["r1"]
    assert rows["random"]["r1_ci"] is None and rows["random"]["r1"] == 75.0
    assert rows["random"]["notes"] == "no per-query ranks (schema 1)"
    assert "r1_ci_lo,r1_ci_hi" in csv_text(TABLES["backbones"](inputs, True))
    board = leaderboard(inputs, True)
    assert "notes" in [c.key for c in board.columns]
    assert [r["notes"] for r in board.rows] == ["no per-query ranks (schema 1)", ""]
    assert "notes" not in [c.key for c in leaderboard(collect([tmp_path / "results"]), True).columns]


def test_interval_of_known_cases():
    import numpy as np

    boot = aggregate.bootstrap
    assert boot([np.ones(40, bool)]) == aggregate.Interval(100.0, 100.0)
    # Within-pair resampling: a pair of hits and a pair of misses always average 50 %.
    assert boot([np.ones(30, bool), np.zeros(30, bool)]) == aggregate.Interval(50.0, 50.0)
    # One pair of 10,000 queries at 30 %: the interval is the binomial one, 30 +- 1.96 sd.
    interval = boot([np.arange(10_000) < 3_000])
    half = 1.96 * np.sqrt(0.3 * 0.7 / 10_000) * 100
    assert interval.lo == pytest.approx(30 - half, abs=0.06)
    assert interval.hi == pytest.approx(30 + half, abs=0.06)


def test_binomial_draws_match_resampling_queries_within_each_pair():
    import numpy as np

    rng = np.random.default_rng(1)
    hits = [rng.random(n) < p for n, p in ((12, 0.4), (40, 0.8), (7, 0.2))]
    explicit = np.array([np.mean([h[rng.integers(0, len(h), len(h))].mean() for h in hits])
                         for _ in range(4000)]) * 100
    ours = aggregate.bootstrap(hits, resamples=4000)
    lo, hi = np.percentile(explicit, [2.5, 97.5])
    assert ours.lo == pytest.approx(lo, abs=1.5) and ours.hi == pytest.approx(hi, abs=1.5)


def test_the_parts_of_the_command_line_are_the_reports_parts():
    assert set(TABLES) <= set(PARTS) and {"curves", "leaderboard"} <= set(PARTS)


def test_unknown_parts_and_formats_are_one_line_errors(tmp_path, capsys):
    assert main(["report", "--results", str(tmp_path), "--out", str(tmp_path / "o"),
                 "--only", "backbone"]) == 2
    assert "--only 'backbone' is not a part of the report; did you mean 'backbones'" in capsys.readouterr().err
    assert main(["report", "--results", str(tmp_path), "--out", str(tmp_path / "o"),
                 "--format", "md,docx"]) == 2
    assert "--format 'docx' is not a format the report writes" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["report", "--results", str(tmp_path), "--out", str(tmp_path / "file")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main(["report", "--results", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert f"--results {tmp_path / 'nowhere'} is not a folder" in capsys.readouterr().err


def test_only_writes_the_named_parts(tmp_path):
    save(tmp_path / "results", zone_record())
    report = build_report([tmp_path / "results"], tmp_path / "out", only=["params", "leaderboard"],
                          formats=("md", "csv"))
    names = sorted(p.relative_to(tmp_path / "out").as_posix() for p in report.written)
    assert names == ["leaderboard.csv", "leaderboard.md", "report.md", "tables/params.csv",
                     "tables/params.md"]


def test_tex_sets_quotes_and_minus_signs_and_every_format_rounds_alike():
    from vinebench.report.aggregate import Interval
    from vinebench.report.render import cell_text, fixed, tex_cell, tex_escape

    assert tex_escape('the "paper" - ours_1') == "the ``paper'' $-$ ours\\_1"
    assert tex_escape("'synthetic twin': the method's ('—')") == "`synthetic twin': the method's (`--')"
    from vinebench.report.render import html_text

    assert html_text("run `a<b` & `c`") == "run <code>a&lt;b</code> &amp; <code>c</code>"
    assert tex_escape("run `vinebench suite run seed_spread` - once") == (
        "run \\texttt{vinebench suite run seed\\_spread} $-$ once")
    assert tex_cell(-38.004, "delta") == "$-$38.00" and tex_cell(11.284, "delta") == "+11.28"
    assert tex_cell(Interval(-1.5, 2.0), "interval") == "[$-$1.50, 2.00]"
    assert tex_cell(None, "delta") == "--" and tex_cell("1-9", "text") == "1-9"
    assert fixed(-0.001) == "0.00" and cell_text(-0.001, "delta") == "+0.00"
    # 2.675 is 2.67499999... in binary: every format prints the same digits
    assert fixed(2.675) == cell_text(2.675, "number") == "2.67"


def test_csv_and_markdown_print_the_same_rounded_numbers(tmp_path):
    save(tmp_path / "results", zone_record())
    table = TABLES["backbones"](collect([tmp_path / "results"]), False)
    md = next(l for l in markdown(table).splitlines() if "scan_context" in l and "Livox" in l)
    csv_line = next(l for l in csv_text(table).splitlines() if l.startswith("scan_context,TEMPO-VINE Livox"))
    md_numbers = [c.strip().lstrip("+") for c in md.split("|")[3:9]]
    assert md_numbers == csv_line.split(",")[2:8]


def test_seasonal_tables_name_the_group_of_untrained_methods_and_prefixes_name_the_paper_network(tmp_path):
    table = TABLES["months"](collect([tmp_path / "none"]), False)
    assert [c.title for c in table.columns][1] == "trained on / database"
    assert any("only the database" in n for n in table.notes) and table.group == "trained_on"
    prefixes = TABLES["prefixes"](collect([tmp_path / "none"]), False)
    assert "R@1% paper (separate MinkUNeXt)" in [c.title for c in prefixes.columns]
    assert "separately trained MinkUNeXt" in prefixes.notes[0]


def test_a_record_on_another_twin_is_flagged_in_its_table(tmp_path):
    root = tmp_path / "results"
    save(root, zone_record("scan_context", synthetic=True, fingerprint="a" * 32))
    save(root, zone_record("fpfh", synthetic=True, fingerprint="a" * 32))
    save(root, zone_record("random", synthetic=True, fingerprint="b" * 32))
    table = TABLES["backbones"](collect([root]), False)
    notes = {r["method"]: r["notes"] for r in table.rows if r["record"]}
    assert notes["random"] == "synthetic twin, another twin (fingerprint bbbbbbbbbbbb; this table's is aaaaaaaaaaaa)"
    assert notes["scan_context"] == notes["fpfh"] == "synthetic twin"
    from vinebench.report.leaderboard import leaderboard

    board = {r["method"]: r["notes"] for r in leaderboard(collect([root]), False).rows}
    assert board["random"] == "another twin (fingerprint bbbbbbbbbbbb; this table's is aaaaaaaaaaaa)"
    assert board["scan_context"] == ""


def test_the_tables_twin_is_that_of_its_newest_record(tmp_path):
    root = tmp_path / "results"
    for method in ("scan_context", "fpfh"):
        save(root, zone_record(method, synthetic=True, fingerprint="a" * 32))
    newer = zone_record("random", synthetic=True, fingerprint="b" * 32)
    newer["provenance"]["date"] = "2026-02-01T00:00:00Z"
    save(root, newer)
    table = TABLES["backbones"](collect([root]), False)
    notes = {r["method"]: r["notes"] for r in table.rows if r["record"]}
    assert notes["random"] == "synthetic twin"
    assert notes["scan_context"] == notes["fpfh"] == (
        "synthetic twin, another twin (fingerprint aaaaaaaaaaaa; this table's is bbbbbbbbbbbb)")


def test_intervals_say_what_they_resample_and_random_gives_its_chance_level(tmp_path):
    root = tmp_path / "results"
    save(root, zone_record("random", synthetic=True))
    table = TABLES["backbones"](collect([root]), True)
    (ci_note,) = [n for n in table.notes if n.startswith("95% CI")]
    assert "within the pair" in ci_note and "training seeds" in ci_note
    (chance,) = [n for n in table.notes if n.startswith("Random's Recall@1%")]
    # zone_record: databases of 250 scans, top 1% = 2 scans, Random's R@1% = 87.5
    assert "tempo_livox_zones 87.50 (databases of 250 scans, top 2)" in chance
    from vinebench.report.leaderboard import leaderboard

    board = leaderboard(collect([root]), True)
    assert chance in board.notes and any(n.startswith("95% CI") for n in board.notes)


def test_latency_is_labelled_by_device_and_threads():
    from vinebench.report.style import device_label

    assert device_label("cpu (1 threads)") == "CPU, 1 thread"
    assert device_label("cpu (11 threads)") == "CPU, 11 threads"
    assert device_label("cuda (NVIDIA H100 80GB HBM3)") == "CUDA, NVIDIA H100 80GB HBM3"


def test_every_method_keeps_one_style_and_the_studies_variants_are_told_apart():
    from vinebench.protocols.suites import SUITES
    from vinebench.report.style import RANDOM, method_style, protocol_title

    assert method_style("random") == RANDOM and RANDOM.linestyle == "--" and RANDOM.colour == "#7f7f7f"
    base = ("pointnetvlad", "lpdnet", "scan_context", "fpfh", "minkloc3dv2", "minkunext",
            "minkunext_vine", "random")
    assert len({(method_style(m).colour, method_style(m).marker) for m in base}) == len(base)
    for suite in ("paper_design", "paper_dimensionality"):
        variants = [m for m in SUITES[suite].methods if "+" in m]
        assert len({method_style(m).colour for m in variants}) == len(variants), suite
        assert all(method_style(m).marker == method_style(m.partition("+")[0]).marker
                   for m in variants)
    assert method_style("my_plugin") == method_style("my_plugin")  # from its name, every time
    assert protocol_title("tempo_livox_zones") == "TEMPO-VINE Livox, zones"
    assert protocol_title("some_protocol") == "some_protocol"
