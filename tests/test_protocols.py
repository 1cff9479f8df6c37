import json

import numpy as np
import pandas as pd
import pytest

from conftest import make_store
from vinebench.errors import DataError, VinebenchError
from vinebench.eval.groundtruth import leakage
from vinebench.protocols.catalogue import (PROTOCOLS, tempo_livox_months, tempo_livox_oioo,
                                           tempo_livox_packages, tempo_livox_run2,
                                           tempo_livox_run2_months, tempo_livox_zones)
from vinebench.protocols.describe import check_disjoint, describe
from vinebench.sites import TEMPO_ZONE_CENTRES

CX, CY = TEMPO_ZONE_CENTRES[0]
CAMPAIGNS = ("2024-02-10", "2024-03-10", "2024-04-10", "2024-05-10", "2024-06-05", "2024-06-25",
             "2024-07-05", "2024-07-25", "2024-08-10", "2024-09-10", "2024-10-10")


def tempo_table(campaigns=CAMPAIGNS, sensor="livox") -> pd.DataFrame:
    rows = []
    for campaign in campaigns:
        runs = {"run1": 10, "run2": 8, **({"run3": 3} if campaign >= "2024-06" else {})}
        for run, n in runs.items():
            for i in range(n):
                rows.append({"scan_id": f"{campaign}_{run}_{i}", "dataset": "tempo-vine", "site": "aglie",
                             "section": "trellis", "campaign": campaign, "date": campaign,
                             "month": int(campaign[5:7]), "run": run, "sensor": sensor,
                             "timestamp": float(n - i) if run == "run2" else float(i),
                             "easting": CX, "northing": CY + 3.0 * i})
        rows.append({**rows[-1], "scan_id": f"{campaign}_pergola1_0", "section": "pergola",
                     "run": "pergola1", "timestamp": 0.0})
    return pd.DataFrame(rows)


def ids(table, rows):
    return sorted(table["scan_id"].iloc[rows])


def test_run2_held_out_queries_run2_against_run1_and_run3():
    table = tempo_table()
    (split,) = tempo_livox_run2.splits(table)
    (pair,) = split.pairs
    assert split.label == "february" and split.tuple_radii == (7.0, 15.0) and split.positive_radius == 5.0
    assert set(table["run"].iloc[pair.queries]) == {"run2"} and len(pair.queries) == 8
    assert set(table["run"].iloc[pair.database]) == {"run1"} and len(pair.database) == 10
    assert set(table["campaign"].iloc[split.train]) == {"2024-02-10"}
    assert ids(table, split.train) == ids(table, pair.database)
    splits = tempo_livox_run2_months.splits(table)
    assert [s.label for s in splits] == ["february", "may", "june_last"]
    june = splits[2]
    assert set(table["campaign"].iloc[june.pairs[0].database]) == {"2024-06-25"}
    assert set(table["run"].iloc[june.pairs[0].database]) == {"run1", "run3"}
    assert ids(table, june.train) == ids(table, split.train)  # trained on February


def test_one_in_one_out_alternates_scans_in_time_order_per_run():
    table = tempo_table()
    splits = tempo_livox_oioo.splits(table)
    assert [s.label for s in splits] == list(CAMPAIGNS)
    feb = splits[0]
    (pair,) = feb.pairs
    assert ids(table, feb.train) == ids(table, pair.database)
    run2_train = sorted(int(s.rsplit("_", 1)[1]) for s in table["scan_id"].iloc[feb.train] if "_run2_" in s)
    assert run2_train == [1, 3, 5, 7]  # run2's timestamps run backwards: index 7 comes first
    assert len(feb.train) == 5 + 4 + 1 and len(pair.queries) == 5 + 4


def test_seasonal_months_is_a_5_by_5_matrix_on_alternate_halves():
    table = tempo_table()
    splits = tempo_livox_months.splits(table)
    labels = [s.label for s in splits]
    assert len(splits) == 25 and labels[0] == "february->february" and labels[-1] == "september->september"
    cell = splits[labels.index("february->june_last")]
    (pair,) = cell.pairs
    assert set(table["campaign"].iloc[cell.train]) == {"2024-02-10"}
    assert set(table["campaign"].iloc[pair.queries]) == {"2024-06-25"}
    oioo_feb = tempo_livox_oioo.splits(table)[0]
    assert ids(table, cell.train) == ids(table, oioo_feb.train)


def test_seasonal_packages_group_the_months():
    table = tempo_table()
    splits = tempo_livox_packages.splits(table)
    assert [s.label for s in splits][:3] == ["early->early", "early->mid", "early->late"] and len(splits) == 9
    mid = splits[4]
    assert set(table["campaign"].iloc[mid.train]) == {"2024-05-10", "2024-06-05", "2024-06-25"}
    late = splits[8]
    assert set(table["month"].iloc[late.pairs[0].queries]) == {7, 8, 9}


@pytest.mark.parametrize("protocol", [p for p in PROTOCOLS if p.dataset == "tempo-vine"], ids=lambda p: p.name)
def test_no_query_is_a_training_scan_or_in_its_database(protocol):
    table = tempo_table(sensor=protocol.sensor)
    if protocol.kind == "zones":
        table = table.assign(easting=table["easting"] + np.where(table["run"] == "run2", 0.5, 0.0))
    for split in protocol.splits(table):
        check_disjoint(split)


def test_a_missing_month_is_an_error_naming_the_cell():
    table = tempo_table(campaigns=("2024-02-10", "2024-05-10"))
    with pytest.raises(DataError, match="cell 'tempo_livox_months/march': the data has no campaign in march"):
        tempo_livox_months.splits(table)


def test_a_campaign_without_run2_is_an_error_naming_the_cell():
    table = tempo_table()
    table = table[~((table["campaign"] == "2024-02-10") & (table["run"] == "run2"))].reset_index(drop=True)
    with pytest.raises(DataError, match="cell tempo_livox_run2/february: .* have no run2"):
        tempo_livox_run2.splits(table)


def test_zone_leakage_is_the_share_of_queries_with_a_training_scan_nearby():
    # One run along the northing axis through zone 0 every 2 m: the zone is |dn| < 23.
    n = CY + np.arange(-40.0, 41.0, 2.0)
    rows = [{"scan_id": f"{r}_{i}", "dataset": "tempo-vine", "site": "aglie", "section": "trellis",
             "campaign": "2024-02-10", "date": "2024-02-10", "month": 2, "run": r, "sensor": "livox",
             "timestamp": float(i), "easting": CX, "northing": v} for r in ("run1", "run2") for i, v in enumerate(n)]
    table = pd.DataFrame(rows)
    (split,) = tempo_livox_zones.splits(table)
    # Queries at dn = -22..22; training scans at |dn| >= 24. Within 5 m: |dn| >= 19, i.e. dn in
    # {-22, -20, 20, 22}: 4 of the 23 queries of each run.
    assert leakage(table, split) == pytest.approx(4 / 23)
    doc = describe(tempo_livox_zones, table)
    assert doc["cells"][0]["queries"] == 46 and doc["cells"][0]["train"] == 36
    assert doc["cells"][0]["leakage"] == pytest.approx(4 / 23)


def test_describe_command_prints_counts_as_json(capsys, zone_store):
    from vinebench.cli import main

    assert main(["protocols", "describe", "tempo_livox_zones", "--data", str(zone_store), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (cell,) = doc["cells"]
    assert cell["database"] == 60 and len(cell["pairs"]) == 2 and cell["train"] == 60 - cell["queries"]
    assert doc["config"]["half_width"] == 23.0 and doc["config"]["shape"] == "square"
    assert doc["data"]["fingerprint"]


def test_an_empty_database_or_query_set_is_refused():
    from vinebench.protocols.base import EvalPair, Split

    with pytest.raises(VinebenchError, match="split 'x', pair 'p': the query set is empty"):
        Split("x", np.arange(3), (EvalPair("p", np.arange(3), np.zeros(0, int)),))


def test_suite_runs_what_exists_reports_what_is_missing_and_resumes(zone_store, tmp_path, monkeypatch):
    from vinebench.protocols import suites
    from vinebench.suite import run_suite

    suite = suites.Suite("mini", "test grid", "none.csv", ("random", "scan_context+nope", "no_such_method"),
                         ("tempo_livox_zones",))
    monkeypatch.setitem(suites.SUITES, "mini", suite)
    first = run_suite("mini", [zone_store], tmp_path / "out", quiet=True)
    assert [o.status for o in first] == ["done", "missing", "missing"]
    assert "no variant 'nope'" in first[1].detail and "unknown method 'no_such_method'" in first[2].detail
    again = run_suite("mini", [zone_store], tmp_path / "out", quiet=True)
    assert [o.status for o in again] == ["reused", "missing", "missing"]
    assert again[0].record == first[0].record


def test_paper_suites_cover_the_paper_tables():
    from vinebench.protocols.suites import SUITES
    from vinebench.registry import protocols

    assert set(SUITES) == {"paper_backbones", "paper_dimensionality", "paper_design", "paper_months",
                           "paper_packages", "paper_prefixes", "seed_spread", "budget_blt"}
    assert SUITES["paper_prefixes"].cells() == [("minkunext_vine", "tempo_livox_run2_months")]
    assert SUITES["seed_spread"].seeds[0] == 42 and len(set(SUITES["seed_spread"].seeds)) == 3
    assert len(SUITES["paper_backbones"].cells()) == 21 and len(SUITES["paper_design"].cells()) == 9
    assert len(SUITES["paper_dimensionality"].methods) == 7
    for suite in SUITES.values():
        assert all(p in protocols.names() for p in suite.protocols)
