"""Each query's top-1 index and distance: in a binary file of their own beside the record (schema
4), read back exactly; a copy of the record without that file loads with everything else; one with
another file is refused; the schema-3 layout (all of it in the sidecar) is still read."""

import gzip
import hashlib
import json

import numpy as np
import pytest

from report_records import M, record, save, zone_sized_pairs
from vinebench import results, top1_file
from vinebench.errors import RecordError


def _with_top1(rec: dict, seed: int = 0) -> dict:
    """`rec` with every query's top-1 detail, as the evaluation makes it."""
    rng = np.random.default_rng(seed)
    for split in rec["splits"]:
        for pair in split["pairs"]:
            n = len(pair["first_hit"])
            distance = rng.random(n).astype(np.float32)
            pair.update({"top1": rng.integers(0, pair["n_database"], n).tolist(),
                         "top1_distance": top1_file.as_reported(distance).tolist(),
                         "top1_class": [0 if r == 0 else 3 for r in pair["first_hit"]],
                         "positive": [1] * n, "row_first_hit": list(pair["first_hit"])})
    return rec


def _zone(pairs: int = 2, queries: int = 4) -> dict:
    ranks = [0, 0, 1, M] * (queries // 4)
    return _with_top1(record("scan_context", "tempo_livox_zones", {
        "tempo_livox_zones": [(f"run{i} <- run{i + 1}", ranks, 250) for i in range(pairs)]}))


def test_the_top1_retrievals_go_to_their_own_file_and_read_back_exactly(tmp_path):
    rec = _zone()
    path = save(tmp_path, rec)
    doc = json.loads(path.read_text())
    (sidecar,) = results.detail_files(path)
    retrievals = path.with_name(doc["detail"]["top1"]["file"])
    assert retrievals.name.startswith("scan_context.top1-") and retrievals.name.endswith(".bin.gz")
    assert results.companion_files(path) == sorted([sidecar, retrievals])
    assert doc["detail"]["top1"]["sha256"] == hashlib.sha256(retrievals.read_bytes()).hexdigest()
    kept = json.loads(gzip.decompress(sidecar.read_bytes()))["splits"][0]["pairs"][0]
    assert "top1" not in kept and "top1_distance" not in kept and kept["top1_class"] == [0, 0, 3, 3]
    assert results.load(path) == rec


def test_a_copy_without_the_top1_file_loads_everything_else(tmp_path):
    rec = _zone()
    path = save(tmp_path, rec)
    path.with_name(json.loads(path.read_text())["detail"]["top1"]["file"]).unlink()
    loaded = results.load(path)
    for split in rec["splits"]:
        for pair in split["pairs"]:
            del pair["top1"], pair["top1_distance"]
    assert loaded == rec


def test_a_damaged_or_foreign_top1_file_is_refused_naming_it(tmp_path):
    path = save(tmp_path, _zone())
    target = path.with_name(json.loads(path.read_text())["detail"]["top1"]["file"])
    other = save(tmp_path / "other", _with_top1(json.loads(json.dumps(_zone())), seed=1))
    target.write_bytes(other.with_name(
        json.loads(other.read_text())["detail"]["top1"]["file"]).read_bytes())
    with pytest.raises(RecordError, match=f"top-1 file {target} of record {path} is damaged "
                                          r"\(its SHA-256 differs from the record's\): delete it"):
        results.load(path)


def test_saving_again_keeps_one_file_of_each_kind(tmp_path):
    path = save(tmp_path, _zone())
    save(tmp_path, _with_top1(_zone(), seed=5))
    assert len(results.detail_files(path)) == 1 and len(results.companion_files(path)) == 2
    plain = record("scan_context", "tempo_livox_zones", {"tempo_livox_zones": [("a", [3], 9)]})
    save(tmp_path, plain)  # without top-1 detail: no top-1 file left behind
    assert results.companion_files(path) == results.detail_files(path)
    assert "top1" not in json.loads(path.read_text())["detail"]


def test_a_schema_3_record_with_its_top1_detail_in_the_sidecar_still_loads(tmp_path):
    rec = _zone()
    path = save(tmp_path, rec)
    doc = json.loads(path.read_text())
    (sidecar,) = results.detail_files(path)
    kept = json.loads(gzip.decompress(sidecar.read_bytes()))
    loaded = results.load(path)
    for split, full in zip(kept["splits"], loaded["splits"]):
        for pair, whole in zip(split["pairs"], full["pairs"]):
            pair.update(top1=whole["top1"], top1_distance=whole["top1_distance"])
    kept["schema_version"] = 3
    data = gzip.compress(json.dumps(kept).encode(), mtime=0)
    for old in results.companion_files(path):
        old.unlink()
    name = "scan_context.detail-" + hashlib.sha256(data).hexdigest()[:16] + ".json.gz"
    path.with_name(name).write_bytes(data)
    doc.update(schema_version=3, detail={"file": name, "sha256": hashlib.sha256(data).hexdigest(),
                                         "bytes": len(data)})
    path.write_text(json.dumps(doc))
    assert results.load(path) == rec | {"schema_version": 3}


def test_a_zone_sized_record_keeps_its_committed_part_small(tmp_path):
    rec = _with_top1(record("scan_context", "tempo_livox_zones",
                            {"tempo_livox_zones": zone_sized_pairs(300)}))
    path = save(tmp_path, rec)
    (sidecar,) = results.detail_files(path)
    top1 = path.with_name(json.loads(path.read_text())["detail"]["top1"]["file"])
    assert sidecar.stat().st_size < 1_000_000 < top1.stat().st_size, (
        sidecar.stat().st_size, top1.stat().st_size)


@pytest.mark.parametrize("bad, why", [
    ({"top1": [-1], "top1_distance": [0.5]}, "a top-1 index is out of range"),
    ({"top1": [1], "top1_distance": [0.123456789]}, "not a float32 value as the evaluation reports it"),
    ({"top1": [1, 2], "top1_distance": [0.5]}, "different lengths"),
])
def test_retrievals_that_do_not_fit_the_file_are_refused(bad, why):
    with pytest.raises(ValueError, match=why):
        top1_file.encode([bad])


def test_some_pairs_with_retrievals_and_some_without_are_refused():
    with pytest.raises(ValueError, match="some pairs but not all"):
        top1_file.encode([{"top1": [1], "top1_distance": [0.5]}, {}])
    assert top1_file.encode([{}, {}]) is None
