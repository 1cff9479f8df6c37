"""The report's vineyard part, from a record scored on a hand-built store whose top-1 outcomes are
known, and from a record made before those scores existed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from report_records import PROVENANCE, save, zone_record
from vineyard_stores import CX, three_runs
from vinebench import results
from vinebench.data.rows import IN_ROW
from vinebench.data.rows_cache import store_labels
from vinebench.data.store import DatasetStore
from vinebench.eval.evaluate import Descriptors, evaluate
from vinebench.eval.outcomes import ADJACENT_ROW, CLASSES, CORRECT
from vinebench.registry import protocol as get_protocol
from vinebench.report import vineyard
from vinebench.report.build import build_report
from vinebench.report.figures import describe
from vinebench.report.inputs import collect
from vinebench.eval.ranking import rank
from vinebench.embedding import query_context
from vinebench.record import Inputs, make_record

PROTOCOL = "tempo_livox_zones"
MIRRORED = "2024-05-15"


def mirrored_record(store: DatasetStore) -> dict:
    """A record whose descriptor is (northing, easting), the May run's easting
    mirrored across the two inter-rows: a May scan and a scan of another run then look alike
    when they lie in opposite inter-rows at the same northing, so every in-row query of a pair
    with May on one side has its top-1 one inter-row over (`adjacent_row`), and every in-row
    query of the February / June pairs its top-1 in its own inter-row (`correct`)."""
    proto = get_protocol(PROTOCOL)
    table = proto.select(store.table)
    splits = proto.splits(table)
    x = table["easting"].to_numpy() - CX
    x = np.where(table["campaign"].to_numpy() == MIRRORED, 2.0 - x, x)
    desc = np.c_[table["northing"].to_numpy(), x].astype(np.float32)
    method = {"name": "scan_context", "variant": None, "spec": "scan_context",
              "family": "handcrafted", "kind": "handcrafted", "dim": 2, "similarity": "euclidean",
              "params": None, "config": {}, "config_hash": "c" * 16, "weights_hash": "none"}
    inputs = Inputs(method=method,
                    protocol={"name": PROTOCOL, "kind": proto.kind, "hash": "p" * 16,
                              "config": proto.config()},
                    dataset={"name": store.dataset, "fingerprint": store.fingerprint,
                             "synthetic": False, "store": str(store.root), "source": {}},
                    code_hash="x")
    evaluation = evaluate(table, splits, Descriptors(np.arange(len(table)), desc),
                          lambda db, q, k: rank(db, q, "euclidean", k), 2,
                          quiet=True, context=query_context(store, table))
    return make_record(inputs, evaluation, 0, {"total_s": 1.0}, dict(PROVENANCE)).to_json()


@pytest.fixture
def scored(tmp_path):
    store = DatasetStore.open(three_runs(tmp_path / "store"))
    folder = tmp_path / "results"
    save(folder, mirrored_record(store))
    return store, folder


def test_the_outcome_table_holds_the_records_shares_beside_its_recall(scored):
    _, folder = scored
    (entry,) = collect([folder]).entries
    rec = entry.record
    outcomes, radius, strata = vineyard.tables(collect([folder]))
    (row,) = outcomes.rows
    assert row["r1"] == rec["recall_at"][0] == pytest.approx(row["correct"] + row["adjacent_row"])
    assert row["row_r1"] == rec["row_recall_at"][0] == pytest.approx(row["correct"])
    assert [row[c] for c in CLASSES] == [rec["top1_outcomes"][c] for c in CLASSES]
    # four of the six pairs have May on one side: their in-row queries are all one row over
    assert row["adjacent_row"] > 50.0 and row["correct"] > 25.0
    assert row["f1max"] == pytest.approx(100 * rec["loop_closure"]["f1max"])
    assert row["headland"] == rec["row_queries"]["headland"] > 0
    assert radius.rows[0]["r1_5"] == rec["recall_at"][0]
    assert radius.rows[0]["row_5"] == pytest.approx(rec["row_recall_at"][0])
    by_name = {r["stratum"]: r for r in strata.rows}
    assert by_name["direction reverse"]["queries"] == rec["strata"]["direction"]["reverse"]["queries"]
    assert by_name["place in row"]["queries"] + by_name["place headland"]["queries"] == \
        rec["queries_evaluated"]
    assert "month gap 3" in by_name   # February against May


def test_the_failure_map_places_each_query_scan_with_its_outcome(scored):
    store, folder = scored
    (entry,) = collect([folder]).entries
    xy, codes, squares = vineyard.failure_positions(entry)
    table = get_protocol(PROTOCOL).select(store.table)
    labels = store_labels(store).for_table(table)
    pairs = [p for s in get_protocol(PROTOCOL).splits(table) for p in s.pairs]
    queried = np.unique(np.concatenate([p.queries for p in pairs]))
    assert len(xy) == len(codes) == len(queried)
    # every in-row scan was queried in two pairs: with May on one side it is one row over, the
    # February-June pair (correct) ties with a May pair and the tie goes to the failure
    scan_xy = table[["easting", "northing"]].to_numpy()
    in_row = {tuple(p) for p in scan_xy[queried][labels.place[queried] == IN_ROW]}
    assert {int(c) for p, c in zip(map(tuple, xy), codes) if p in in_row} == {ADJACENT_ROW}
    assert set(codes.tolist()) <= {CORRECT, ADJACENT_ROW}
    assert squares == tuple((c, get_protocol(PROTOCOL).half_width)
                            for c in get_protocol(PROTOCOL).centres)


def test_the_failure_map_finds_a_store_the_record_names_inside_the_cache(scored, monkeypatch):
    store, folder = scored
    monkeypatch.setenv("VINEBENCH_CACHE", str(store.root.parent))
    (entry,) = collect([folder]).entries
    named = {**entry.record, "dataset": {**entry.record["dataset"],
                                         "store": f"<cache>/{store.root.name}"}}
    xy, _, _ = vineyard.failure_positions(replace(entry, record=named))
    assert len(xy) == len(vineyard.failure_positions(entry)[0]) > 0
    monkeypatch.setenv("VINEBENCH_CACHE", str(store.root.parent / "elsewhere"))
    assert vineyard.failure_positions(replace(entry, record=named)) is None


def test_the_report_draws_the_figures_and_is_the_same_twice(scored, tmp_path):
    store, folder = scored
    first = build_report([folder], tmp_path / "a", only=["vineyard"], formats=("md", "png", "csv"))
    again = build_report([folder], tmp_path / "b", only=["vineyard"], formats=("md", "png", "csv"))
    names = sorted(p.relative_to(tmp_path / "a").as_posix() for p in first.written)
    assert names == sorted(p.relative_to(tmp_path / "b").as_posix() for p in again.written)
    assert [n for n in names if n.startswith("figures/")] == [
        f"figures/failures-{PROTOCOL}-scan_context-{collect([folder]).entries[0].slug}.png",
        f"figures/outcomes-{PROTOCOL}.png", f"figures/pr-{PROTOCOL}.png",
        f"figures/radius-{PROTOCOL}.png"]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    text = (tmp_path / "a" / "report.md").read_text()
    assert "## Top-1 outcomes, TEMPO-VINE Livox, zones" in text
    assert "## Strata, TEMPO-VINE Livox, zones" in text
    # without the store there is no map, and the rest stays
    results_dir = tmp_path / "moved"
    rec = results.load(next(folder.rglob("scan_context.json")))
    rec["dataset"]["store"] = str(tmp_path / "no-store")
    save(results_dir, rec)
    moved = build_report([results_dir], tmp_path / "c", only=["vineyard"], formats=("png",))
    assert sorted(p.name for p in moved.written) == [
        f"outcomes-{PROTOCOL}.png", f"pr-{PROTOCOL}.png", f"radius-{PROTOCOL}.png"]


def test_a_record_made_before_the_scores_is_listed_without_numbers(tmp_path):
    save(tmp_path / "r", zone_record())
    inputs = collect([tmp_path / "r"])
    (outcomes,) = vineyard.tables(inputs)
    (row,) = outcomes.rows
    assert row["r1"] == 75.0 and vineyard.OLDER in row["notes"]
    assert all(row.get(c) is None for c in CLASSES)
    assert vineyard.figures(inputs) == {}


def test_a_variant_record_is_named_by_its_file_in_the_tables_and_figures(scored, tmp_path):
    store, folder = scored
    rec = results.load(next(folder.rglob("scan_context.json")))
    results.save(results.record_path(folder, rec["dataset"]["name"], PROTOCOL,
                                     "scan_context-epochs6"), rec)
    inputs = collect([folder])
    outcomes, radius, strata = vineyard.tables(inputs)
    assert sorted(r["method"] for r in outcomes.rows) == ["scan_context", "scan_context-epochs6"]
    assert sorted(r["method"] for r in radius.rows) == ["scan_context", "scan_context-epochs6"]
    (variant,) = [e for e in inputs.entries if e.variant]
    assert describe(variant).startswith("scan_context-epochs6 #")
