import json

import numpy as np
import pytest

from conftest import make_store
from vinebench import embedding, results
from vinebench.data.store import DatasetStore
from vinebench.errors import DataError, RecordError
from vinebench.protocols.catalogue import tempo_livox_zones
from vinebench.sites import TEMPO_ZONE_CENTRES
from vinebench.registry import build_method, methods
from vinebench.runner import RunOptions, run

CX, CY = TEMPO_ZONE_CENTRES[0]


@pytest.fixture
def oracle():
    methods.register("xy_oracle", "oracle_method:ENTRY", origin="tests")
    yield "xy_oracle"
    methods.unregister("xy_oracle")


def position_clouds(runs):
    """Clouds whose first point holds the scan's position relative to the zone centre."""
    return {key: [np.array([[x - CX, y - CY, 0.0, 1.0], [1, 1, 1, 1]], np.float32) for x, y in xy]
            for key, xy in runs.items()}


def test_oracle_method_gets_exact_recall_through_the_whole_pipeline(tmp_path, oracle):
    line = np.c_[np.full(30, CX), CY - 29 + 2.0 * np.arange(30)]
    runs = {("2024-02-15", "run1"): line, ("2024-02-15", "run2"): line + [0.5, 0.3]}
    store = make_store(tmp_path / "s", runs, position_clouds(runs))
    out = run(RunOptions(method=oracle, protocol="tempo_livox_zones", data=store,
                         out=tmp_path / "out", quiet=True)).record
    in_zone = int((np.abs(line[:, 1] - CY) < 23).sum() + (np.abs(line[:, 1] + 0.3 - CY) < 23).sum())
    assert out["queries_evaluated"] == in_zone and out["queries_skipped"] == 0 and out["pairs"] == 2
    assert out["recall_at"] == [100.0] * 25 and out["recall_at_1pct"] == 100.0 and out["mrr"] == 1.0
    # The 1-D prefix (x only) cannot tell places along the line apart: all candidates tie on x.
    assert out["prefixes"]["1"]["recall_at"][0] < 100.0 and out["prefixes"]["2"]["mrr"] == 1.0
    assert [s["train"] for s in out["splits"]] == [60 - in_zone]


def naive_metrics(db_desc, q_desc, db_xy, q_xy):
    """Recall@N, Recall@1% and MRR of one pair, by loops over the definitions."""
    n_db = len(db_desc)
    top = max(int(round(n_db / 100)), 1)
    hits, rr, r1 = np.zeros(25), [], []
    for d, xy in zip(q_desc, q_xy):
        true = {j for j in range(n_db) if np.hypot(*(db_xy[j] - xy)) <= 5.0}
        if not true:
            continue
        dist = ((db_desc.astype(np.float64) - d) ** 2).sum(1)
        order = sorted(range(n_db), key=lambda j: (dist[j], j))
        first = next((i for i, j in enumerate(order) if j in true), None)
        hits += [first is not None and first < n for n in range(1, 26)]
        rr.append(1 / (first + 1) if first is not None and first < 25 else 0.0)
        r1.append(first is not None and first < top)
    return hits / len(rr) * 100, np.mean(r1) * 100, np.mean(rr), len(rr)


def test_random_baseline_record_equals_a_naive_evaluation(zone_store, tmp_path):
    rec = run(RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                         out=tmp_path / "out", quiet=True)).record
    store = DatasetStore.open(zone_store)
    table = tempo_livox_zones.select(store.table)
    split = tempo_livox_zones.splits(table)[0]
    desc = build_method("random").embed([store.cloud(i) for i in range(len(store.table))])
    xy = table[["easting", "northing"]].to_numpy()
    per_pair = [naive_metrics(desc[p.database], desc[p.queries], xy[p.database], xy[p.queries])
                for p in split.pairs]
    assert rec["recall_at"] == pytest.approx(np.mean([p[0] for p in per_pair], axis=0).tolist())
    assert rec["recall_at_1pct"] == pytest.approx(np.mean([p[1] for p in per_pair]))
    assert rec["mrr"] == pytest.approx(np.mean([p[2] for p in per_pair]))
    assert rec["queries_evaluated"] == sum(p[3] for p in per_pair)
    assert rec["dataset"]["fingerprint"] == store.fingerprint and not rec["dataset"]["synthetic"]
    prov = rec["provenance"]
    assert {"vinebench", "git", "python", "numpy", "torch", "open3d", "device", "seed", "date"} <= set(prov)


def test_provenance_names_torch_threads_which_change_a_trained_model():
    import torch

    from vinebench.provenance import provenance

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert provenance("cpu", 0)["torch_threads"] == 1
    finally:
        torch.set_num_threads(before)


def test_same_run_twice_gives_the_same_numbers(zone_store, tmp_path):
    a = run(RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                       out=tmp_path / "a", quiet=True, cache=False)).record
    b = run(RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                       out=tmp_path / "b", quiet=True, cache=False)).record
    assert a["splits"] == b["splits"] and a["recall_at"] == b["recall_at"]


def test_a_rerun_over_a_complete_record_does_no_work(zone_store, tmp_path, monkeypatch):
    opts = RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                      out=tmp_path / "out", quiet=True)
    first = run(opts)
    assert not first.reused
    monkeypatch.setattr(embedding, "embed_rows", lambda *a, **k: pytest.fail("embedded again"))
    second = run(opts)
    assert second.reused and second.record == first.record


def test_descriptor_cache_spares_re_embedding_and_no_cache_turns_it_off(zone_store, tmp_path):
    base = dict(method="random", protocol="tempo_livox_zones", data=zone_store, quiet=True,
                out=tmp_path / "out")
    first = run(RunOptions(**base)).record["timings"]
    again = run(RunOptions(**base, overwrite="always")).record["timings"]
    fresh = run(RunOptions(**base, overwrite="always", cache=False)).record["timings"]
    assert first["scans_embedded"] == 60 and first["scans_from_cache"] == 0
    assert again["scans_embedded"] == 0 and again["scans_from_cache"] == 60
    assert fresh["scans_embedded"] == 60 and fresh["scans_from_cache"] == 0


def test_a_record_from_other_inputs_is_not_silently_reused(zone_store, tmp_path):
    opts = RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                      out=tmp_path / "out", quiet=True)
    run(opts)
    changed = RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                         out=tmp_path / "out", quiet=True)
    path = run(changed).path
    rec = json.loads(path.read_text())
    rec["dataset"]["fingerprint"] = "0" * 32
    path.write_text(json.dumps(rec))
    with pytest.raises(RecordError, match="other inputs .*another --data store"):
        run(changed)
    edited = path.read_bytes()
    with pytest.raises(RecordError, match="other inputs .*another --data store.*--overwrite never keeps"):
        run(RunOptions(**{**vars(changed), "overwrite": "never"}))
    assert path.read_bytes() == edited
    redone = run(RunOptions(**{**vars(changed), "overwrite": "always"}))
    assert not redone.reused and redone.record["dataset"]["fingerprint"] != "0" * 32


def test_nan_points_are_dropped_and_counted_and_an_all_nan_cloud_is_refused(tmp_path):
    line = np.c_[np.full(6, CX), CY - 5 + 2.0 * np.arange(6)]
    runs = {("2024-02-15", "run1"): line, ("2024-02-15", "run2"): line}
    clouds = {k: [np.random.default_rng(i).normal(0, 5, (50, 4)).astype(np.float32)
                  for i in range(6)] for k in runs}
    clouds[("2024-02-15", "run1")][2][:3, 1] = np.nan
    clouds[("2024-02-15", "run2")][4][0, 2] = np.inf
    store = make_store(tmp_path / "s", runs, clouds)
    rec = run(RunOptions(method="random", protocol="tempo_livox_zones", data=store,
                         out=tmp_path / "out", quiet=True)).record
    assert rec["points_dropped_nonfinite"] == 4
    clouds[("2024-02-15", "run2")][1][:, 0] = np.nan
    bad = make_store(tmp_path / "bad", runs, clouds)
    with pytest.raises(DataError, match=r"scan 2024-02-15_run2_livox_1 of .*all 50 points are NaN"):
        run(RunOptions(method="random", protocol="tempo_livox_zones", data=bad,
                       out=tmp_path / "out2", quiet=True))


def test_the_wrong_dataset_for_a_protocol_is_a_clear_error(zone_store, tmp_path):
    with pytest.raises(Exception, match="is for dataset 'blt'"):
        run(RunOptions(method="random", protocol="blt_zones", data=zone_store, out=tmp_path, quiet=True))


def test_no_scan_in_a_test_zone_is_a_clear_error(tmp_path):
    far = np.c_[np.full(5, CX + 500), CY + np.arange(5.0)]
    store = make_store(tmp_path / "s", {("2024-02-15", "run1"): far, ("2024-02-15", "run2"): far})
    with pytest.raises(DataError, match="no scan lies in a test zone"):
        run(RunOptions(method="random", protocol="tempo_livox_zones", data=store, out=tmp_path, quiet=True))


def test_a_malformed_record_is_rejected_naming_the_file(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("{not json")
    with pytest.raises(RecordError, match=f"record {path} is not valid JSON"):
        results.load(path)
    path.write_text(json.dumps({"schema_version": 1, "method": {}}))
    with pytest.raises(RecordError, match=f"record {path}: field 'protocol' is missing"):
        results.load(path)


def test_a_pair_without_true_matches_is_kept_in_the_record_and_counted(tmp_path):
    here = np.c_[np.full(10, CX), CY - 9 + 2.0 * np.arange(10)]
    far = here + [300.0, 0.0]  # a run elsewhere: its database holds no match for the others
    runs = {("2024-02-15", "run1"): here, ("2024-02-15", "run2"): here + [0.3, 0.3],
            ("2024-02-15", "run3"): far}
    store = make_store(tmp_path / "s", runs)
    rec = run(RunOptions(method="random", protocol="tempo_livox_zones", data=store,
                         out=tmp_path / "out", quiet=True)).record
    pairs = {p["label"]: p for p in rec["splits"][0]["pairs"]}
    empty = [p for p in pairs.values() if p["queries_evaluated"] == 0]
    # run3 has no query (no scan in a zone) but is a database: 3 databases x 2 query runs - 2 same
    assert rec["pairs"] == 4 and rec["pairs_without_matches"] == len(empty) == 2
    assert all(p["recall_at"] is None and p["recall_at_1pct"] is None for p in empty)
    assert results.load(tmp_path / "out" / "tempo-vine" / "tempo_livox_zones" / "random.json")


def test_a_record_reads_back_as_the_typed_object_that_was_written(zone_store, tmp_path):
    from vinebench.record import Record

    done = run(RunOptions(method="random", protocol="tempo_livox_zones", data=zone_store,
                          out=tmp_path / "out", quiet=True))
    record = Record.load(done.path)
    assert record.to_json() == done.record and list(record.to_json()) == list(done.record)
    assert record.method["name"] == "random" and record.training is None
    assert record.summary.queries_evaluated == done.record["queries_evaluated"] > 0
    assert "loop_closure_curve" in record.vineyard and "splits" not in record.vineyard
    plain = {k: v for k, v in done.record.items() if k not in record.vineyard}
    assert Record.from_json(plain).vineyard == {}
    assert Record.from_json(plain).to_json() == plain

