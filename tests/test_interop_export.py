"""`vinebench export`: the files PointNetVLAD and MinkLoc3Dv2 read, read back as they read them."""

import json
import math
import pickletools
from pathlib import Path

import numpy as np
import pytest

from interop_fixtures import (EAST, NORTH, get_queries_dict, get_sets_dict, in_sorted_array,
                              interop_store, load_minkloc_queries, load_pc_file, load_raw_bin,
                              scan_id)
from vinebench.cli import main
from vinebench.data.clouds import clean_cloud
from vinebench.data.store import DatasetStore
from vinebench.eval.groundtruth import true_matches
from vinebench.interop import export as export_module
from vinebench.interop.export import export_pnv
from vinebench.methods.pointsample import PointSampling
from vinebench.protocols.catalogue import tempo_livox_oioo, tempo_livox_zones


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("interop")
    store = interop_store(root / "store")
    assert main(["export", "--protocol", "tempo_livox_zones", "--data", str(store), "--format",
                 "pnv", "--out", str(root / "out"), "--quiet"]) == 0
    manifest = json.loads((root / "out" / "manifest.json").read_text())
    return root, DatasetStore.open(store), manifest


def files(exported, key):
    root, _, manifest = exported
    return root / "out" / manifest["cells"][0]["files"][key]


def scan_of(path: str) -> str:
    return path.rsplit("/", 1)[1].removesuffix(".bin")


def north_of(store, sid: str) -> float:
    return float(store.table.set_index("scan_id").loc[sid, "northing"]) - NORTH


def test_pnv_training_tuples_have_the_protocols_radii_on_known_positions(exported):
    root, store, manifest = exported
    queries = get_queries_dict(files(exported, "training_pnv"))
    assert manifest["cells"][0]["tuple_radii"] == [7.0, 15.0]
    assert sorted(queries) == list(range(6)) and manifest["cells"][0]["train"] == 6
    ids = {k: scan_of(q["query"]) for k, q in queries.items()}
    key = {sid: k for k, sid in ids.items()}
    a = queries[key[scan_id("run1", 0)]]
    assert {ids[k] for k in a["positives"]} == {scan_id("run2", 3)}
    assert {ids[k] for k in a["negatives"]} == {scan_id("run1", 15), scan_id("run2", 18)}
    for k, q in queries.items():
        north = north_of(store, ids[k])
        dist = {j: abs(north_of(store, ids[j]) - north) for j in queries}
        assert q["positives"] == sorted(j for j in queries if j != k and dist[j] < 7)
        assert q["negatives"] == sorted(j for j in queries if dist[j] >= 15)
        assert k not in q["positives"] and k not in q["negatives"]
        assert (q["northing"], q["easting"]) == (NORTH + north, EAST)
        assert all(type(j) is int for j in q["positives"] + q["negatives"])


def test_minkloc_training_tuples_load_into_its_class_and_give_its_masks(exported, tmp_path):
    root, store, _ = exported
    queries, TrainingTuple = load_minkloc_queries(files(exported, "training_minkloc"), tmp_path)
    pnv = get_queries_dict(files(exported, "training_pnv"))
    assert sorted(queries) == sorted(pnv)
    for k, t in queries.items():
        assert isinstance(t, TrainingTuple) and t.id == k
        assert t.positives.dtype == np.int64 and t.non_negatives.dtype == np.int64
        assert list(t.positives) == pnv[k]["positives"]
        assert list(np.sort(t.non_negatives)) == list(t.non_negatives)
        assert k in t.non_negatives and k not in t.positives
        assert sorted(set(range(len(queries))) - set(t.non_negatives)) == pnv[k]["negatives"]
        assert t.position.shape == (2,) and list(t.position) == [pnv[k]["northing"], pnv[k]["easting"]]
        sid = scan_of(t.rel_scan_filepath)
        assert sid == scan_of(pnv[k]["query"]) and t.rel_scan_filepath.startswith("clouds/raw/")
        stamp = store.table.set_index("scan_id").loc[sid, "timestamp"]
        assert t.timestamp == round(stamp * 1e6) and type(t.timestamp) is int
    # MinkLoc3Dv2's collate_fn: a positives mask and a negatives mask over a batch of ids
    labels = list(queries)
    positives = [[in_sorted_array(e, queries[q].positives) for e in labels] for q in labels]
    negatives = [[not in_sorted_array(e, queries[q].non_negatives) for e in labels] for q in labels]
    for i, q in enumerate(labels):
        assert [labels[j] for j in np.flatnonzero(positives[i])] == pnv[q]["positives"]
        assert [labels[j] for j in np.flatnonzero(negatives[i])] == pnv[q]["negatives"]


def test_pickles_name_no_numpy_internals_and_use_protocol_3(exported):
    allowed = {"numpy array", "datasets.base_datasets TrainingTuple"}
    for key in ("training_pnv", "training_minkloc", "pnv_database", "pnv_query",
                "minkloc_database", "minkloc_query"):
        data = files(exported, key).read_bytes()
        ops = list(pickletools.genops(data))
        assert ops[0][0].name == "PROTO" and ops[0][1] == 3
        names = {arg for op, arg, _ in ops if op.name == "GLOBAL"}
        assert names <= (allowed if key == "training_minkloc" else set()), (key, names)
        pickletools.dis(data, out=open("/dev/null", "w"))  # a well-formed stack, every mark closed


def test_evaluation_sets_hold_vinebenchs_ground_truth_and_its_pairs(exported):
    root, store, manifest = exported
    table = tempo_livox_zones.select(store.table)
    split = tempo_livox_zones.splits(table)[0]
    databases = get_sets_dict(files(exported, "pnv_database"))
    query_sets = get_sets_dict(files(exported, "pnv_query"))
    cell = manifest["cells"][0]
    assert cell["pnv_all_pairs"] and len(databases) == len(query_sets) == 2
    xy = table[["easting", "northing"]].to_numpy()
    row_of = {sid: r for r, sid in enumerate(table["scan_id"])}
    exported_pairs = []
    for p in split.pairs:
        db_ids = [table["scan_id"][r] for r in p.database]
        q_ids = [table["scan_id"][r] for r in p.queries]
        i = next(i for i, d in enumerate(databases) if [scan_of(e["query"]) for e in d.values()] == db_ids)
        j = next(j for j, q in enumerate(query_sets) if [scan_of(e["query"]) for e in q.values()] == q_ids)
        exported_pairs.append({"label": p.label, "database": i, "queries": j})
        expected = true_matches(xy[p.database], xy[p.queries], 5.0)
        for k, entry in query_sets[j].items():
            assert entry[i] == expected[k].tolist()
            r = row_of[scan_of(entry["query"])]
            assert (entry["easting"], entry["northing"]) == tuple(xy[r])
    assert cell["pairs"] == exported_pairs
    # the hand-placed boundaries: 5.0 m is a true match (inclusive)
    run1, run2 = (0, 1) if scan_of(databases[0][0]["query"]).startswith("2024-02-15_run1") else (1, 0)
    q40 = next(e for e in query_sets[run1].values() if scan_of(e["query"]) == scan_id("run1", 40))
    assert [scan_of(databases[run2][k]["query"]) for k in q40[run2]] == [scan_id("run2", 35),
                                                                          scan_id("run2", 45)]
    # PointNetVLAD's all-pairs loop reads exactly these pairs, and no same-run one
    looped = [(m, n) for m in range(len(query_sets)) for n in range(len(query_sets)) if m != n]
    assert sorted(looped) == sorted((p["database"], p["queries"]) for p in cell["pairs"])
    assert all(m not in e for m, q in enumerate(query_sets) for e in q.values())
    # the MinkLoc variant: the same sets on the raw clouds
    for pnv_key, mink_key in (("pnv_database", "minkloc_database"), ("pnv_query", "minkloc_query")):
        pnv, mink = get_sets_dict(files(exported, pnv_key)), get_sets_dict(files(exported, mink_key))
        for a, b in zip(pnv, mink):
            for k in a:
                assert b[k]["query"] == a[k]["query"].replace("clouds/pnv/", "clouds/raw/", 1)
                assert {x: v for x, v in a[k].items() if x != "query"} == \
                       {x: v for x, v in b[k].items() if x != "query"}


def test_clouds_have_the_readers_dtype_shape_and_normalisation(exported):
    root, store, manifest = exported
    named = {e["query"] for d in get_sets_dict(files(exported, "pnv_database")) for e in d.values()}
    named |= {q["query"] for q in get_queries_dict(files(exported, "training_pnv")).values()}
    sampling = PointSampling.from_config(manifest["clouds"]["pnv"]["sampling"])
    rows = {sid: r for r, sid in enumerate(store.table["scan_id"])}
    assert len(named) == manifest["scans"] == 10
    for path in named:
        pc = load_pc_file(root / "out", path)
        assert pc.shape == (4096, 3) and pc.dtype == np.float64
        assert np.allclose(pc.mean(axis=0), 0, atol=1e-6) and math.isclose(np.abs(pc).max(), 1.0)
        cloud = clean_cloud(store.cloud(rows[scan_of(path)]), "")[0]
        assert np.array_equal(pc, sampling(cloud).astype(np.float64))
        raw = load_raw_bin(root / "out" / path.replace("clouds/pnv/", "clouds/raw/", 1))
        assert raw.dtype == np.float32 and np.array_equal(raw, cloud)
    ids = (root / "out" / "scan_ids.txt").read_text().splitlines()
    assert ids == tempo_livox_zones.select(store.table)["scan_id"].tolist()
    readme = (root / "out" / "README.md").read_text()
    assert "PointNetVLAD" in readme and "MinkLoc3Dv2" in readme and "pnv_all_pairs" in readme


def test_export_is_deterministic_and_ids_match_the_folder(exported, tmp_path):
    root, store, _ = exported
    assert main(["export", "--protocol", "tempo_livox_zones", "--data", str(store.root),
                 "--format", "pnv", "--out", str(tmp_path / "again"), "--quiet"]) == 0
    first = {p.relative_to(root / "out"): p.read_bytes() for p in (root / "out").rglob("*") if p.is_file()}
    again = {p.relative_to(tmp_path / "again"): p.read_bytes()
             for p in (tmp_path / "again").rglob("*") if p.is_file()}
    assert first == again
    assert main(["export", "--protocol", "tempo_livox_zones", "--data", str(store.root),
                 "--format", "ids", "--out", str(tmp_path / "ids.txt")]) == 0
    assert (tmp_path / "ids.txt").read_bytes() == first[Path("scan_ids.txt")]


def test_a_one_pair_cell_marks_its_pair_by_key_and_not_as_all_pairs(exported, tmp_path):
    root, store, _ = exported
    export_pnv(tempo_livox_oioo, store, tmp_path / "oioo", quiet=True)
    manifest = json.loads((tmp_path / "oioo" / "manifest.json").read_text())
    (cell,) = manifest["cells"]
    assert cell["folder"] == "2024-02-15" and not cell["pnv_all_pairs"]
    assert cell["pairs"] == [{"label": "2024-02-15: even <- odd", "database": 0, "queries": 0}]
    query_sets = get_sets_dict(tmp_path / "oioo" / cell["files"]["pnv_query"])
    assert all(0 in e for e in query_sets[0].values())


def test_an_interrupted_export_leaves_nothing_and_a_full_out_is_refused(exported, tmp_path,
                                                                       monkeypatch, capsys):
    _, store, _ = exported

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(export_module, "_write_clouds", interrupted)
    code = main(["export", "--protocol", "tempo_livox_zones", "--data", str(store.root),
                 "--format", "pnv", "--out", str(tmp_path / "out"), "--quiet"])
    assert code == 130 and list(tmp_path.iterdir()) == []
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    (tmp_path / "ids.txt").write_text("x\n")
    capsys.readouterr()
    for fmt, out in (("pnv", "full"), ("ids", "ids.txt")):
        code = main(["export", "--protocol", "tempo_livox_zones", "--data", str(store.root),
                     "--format", fmt, "--out", str(tmp_path / out)])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and err.startswith(f"vinebench: error: --out {tmp_path / out}")
    assert (tmp_path / "ids.txt").read_text() == "x\n"


def test_export_checks_its_out_before_it_opens_any_data(tmp_path, monkeypatch, capsys):
    import vinebench.runner

    monkeypatch.setattr(vinebench.runner, "open_data", lambda *a, **k: pytest.fail("data opened"))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    assert main(["export", "--protocol", "tempo_livox_zones", "--format", "pnv",
                 "--out", str(tmp_path / "full")]) == 2
    assert "exists and is not empty" in capsys.readouterr().err


def test_a_protocol_of_another_dataset_is_refused_in_one_line(exported, tmp_path, capsys):
    _, store, _ = exported
    assert main(["export", "--protocol", "blt_zones", "--data", str(store.root), "--format",
                 "pnv", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "needs blt scans" in err and err.count("\n") == 1 and not (tmp_path / "out").exists()
