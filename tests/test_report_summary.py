"""The report's summary, checked against numbers recomputed here from the records themselves:
coverage, rank agreement with the paper, the twin's hardness, the training budget."""

import itertools
import statistics

import pytest

from report_records import M, record, save
from vinebench.report import paper
from vinebench.report.build import build_report
from vinebench.report.inputs import collect
from vinebench.report.summary import kendall_tau, summarise

# Four queries per record on blt_zones, each database 100 scans: Recall@1% looks at the first hit only.
RANKS = {"scan_context": [0, 0, 0, M], "fpfh": [0, M, M, M], "minkunext": [0, 0, M, M],
         "minkunext_vine": [M, M, M, M]}


def blt_records(root):
    for spec, ranks in RANKS.items():
        save(root, record(spec, "blt_zones", {"blt_zones": [("run1 <- run2", ranks, 100)]},
                          synthetic=True, recipe="cpu" if spec.startswith("mink") else None))
    return root


def hits(ranks):
    return 100.0 * sum(r != M and r < 1 for r in ranks) / len(ranks)


def test_the_summary_numbers_are_those_of_the_records(tmp_path):
    summary = summarise(collect([blt_records(tmp_path / "results")]))
    twin = {spec: hits(ranks) for spec, ranks in RANKS.items()}
    published = {spec: paper.backbones()[(spec, "blt_zones")] for spec in RANKS}

    # rank agreement: concordant minus discordant pairs over all pairs (no ties here)
    pairs = list(itertools.combinations(RANKS, 2))
    sign = [(twin[a] - twin[b]) * (published[a].r1pct - published[b].r1pct) for a, b in pairs]
    expected_tau = (sum(s > 0 for s in sign) - sum(s < 0 for s in sign)) / len(pairs)
    (blt,) = [a for a in summary.agreement if a.table == "backbones" and a.dataset == "BLT"]
    assert blt.n == 4 and blt.tau == pytest.approx(expected_tau) and expected_tau == pytest.approx(4 / 6)
    assert blt.best_twin == max(twin, key=twin.get) == "scan_context"
    assert blt.best_paper == max(published, key=lambda s: published[s].r1pct) == "scan_context"
    velodyne = [a for a in summary.agreement if a.dataset == "TEMPO-VINE Velodyne"]
    assert velodyne and velodyne[0].n == 0 and velodyne[0].tau is None

    # coverage: 7 methods x 3 datasets in the backbone table, 5 of them learned
    (backbones,) = [c for c in summary.coverage if c.table == "backbones"]
    assert (backbones.learned, backbones.learned_total, backbones.cells, backbones.total) == (2, 15, 4, 21)
    (months,) = [c for c in summary.coverage if c.table == "months"]
    assert (months.learned, months.learned_total) == (0, 25)

    # hardness: the handcrafted methods' twin - paper differences (twin rounded as printed)
    for key, metric in (("r1pct", "R@1%"), ("r1", "R@1")):
        deltas = [twin[s] - getattr(published[s], key) for s in ("scan_context", "fpfh")]
        (h,) = [h for h in summary.hardness if h.dataset == "BLT" and h.metric == metric]
        assert h.median == pytest.approx(statistics.median(deltas)) and h.n == 2

    # budget: the records name no training plan, so no share can be given
    assert {(b.method, b.recipe, b.records) for b in summary.budget} == {
        ("minkunext", "cpu", 1), ("minkunext_vine", "cpu", 1)}
    assert all(b.share_lo is None for b in summary.budget)
    assert "synthetic twins" in summary.citation() and "never as a reproduction" in summary.citation()


def test_a_variant_in_the_parameter_table_is_no_cell_of_the_papers(tmp_path):
    root = tmp_path / "results"
    for spec in ("minkunext_vine", "minkunext_vine+design5"):
        save(root, record(spec, "tempo_livox_run2", {"february": [("p", [0, M], 100)]},
                          synthetic=True, recipe="cpu", params=27_862_000))
    (params,) = [c for c in summarise(collect([root])).coverage if c.table == "params"]
    # the paper counts five learned methods; the variant's row adds none
    assert (params.learned, params.learned_total, params.cells, params.total) == (1, 5, 1, 5)


def test_the_budget_compares_the_recorded_plan_with_the_papers(tmp_path):
    root = tmp_path / "results"
    rec = record("minkunext", "blt_zones", {"blt_zones": [("p", [0], 100)]}, recipe="cpu")
    rec["training"] = {"recipe": "cpu", "seed": 42, "plan": {"settings": {
        "epochs": 3, "batch_size": 256, "max_batches": 5, "quadruplets": None}}}
    rec["splits"][0]["train"] = 2000
    save(root, rec)
    (b,) = summarise(collect([root])).budget
    # ours: 3 epochs x min(2,000 scans, 5 batches x 256) = 3,840 clouds; paper: 400 epochs x 2,000
    assert b.epochs == "3" and b.paper_epochs == "400"
    assert b.share_lo == b.share_hi == pytest.approx(100 * 3 * 1280 / (400 * 2000))


def test_kendall_tau_counts_ties_in_neither_order():
    assert kendall_tau([1, 2, 3], [10, 20, 30]) == 1.0
    assert kendall_tau([1, 2, 3], [30, 20, 10]) == -1.0
    assert kendall_tau([1, 1, 2], [1, 2, 3]) == pytest.approx(2 / (3 * 2) ** 0.5)
    assert kendall_tau([1, 1], [1, 2]) is None


def test_the_summary_comes_first_in_the_report_and_changes_with_the_records(tmp_path):
    root = blt_records(tmp_path / "results")
    build_report([root], tmp_path / "before", only=["backbones", "design"], formats=["md", "png"])
    text = (tmp_path / "before" / "report.md").read_text()
    summary_at = text.index("## Summary")
    first_table = min(i for i, line in enumerate(text.splitlines()) if line.startswith("|"))
    assert summary_at < len("\n".join(text.splitlines()[:first_table]))
    assert "backbones BLT 0.67" in text and "backbones 2/15" in text
    assert "curves-design" in text and "waits for records of minkunext+design1" in text
    assert (tmp_path / "before" / "figures" / "twin-vs-paper.png").exists()
    save(root, record("lpdnet", "blt_zones", {"blt_zones": [("p", [0, 0, 0, 0], 100)]}, synthetic=True))
    build_report([root], tmp_path / "after", only=["backbones"], formats=["md"])
    assert "backbones 3/15" in (tmp_path / "after" / "report.md").read_text()


def test_the_summary_names_the_records_made_on_another_twin(tmp_path):
    root = blt_records(tmp_path / "results")  # all on twin ffff...
    save(root, record("lpdnet", "blt_zones", {"blt_zones": [("p", [0, M], 100)]}, synthetic=True,
                      fingerprint="e" * 32))
    inputs = collect([root])
    (lpdnet,) = [e for e in inputs.entries if e.spec == "lpdnet"]
    summary = summarise(inputs)
    assert summary.other_twin == [f"{lpdnet.ref} (lpdnet on blt_zones)"]
    assert any(f"{lpdnet.ref} (lpdnet on blt_zones)" in line and "another twin" in line
               for line in summary.sentences())
    assert summarise(collect([blt_records(tmp_path / "clean")])).other_twin == []
