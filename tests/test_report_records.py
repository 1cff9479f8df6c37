"""Records: per-query ranks (and top-1 outcomes) in a compressed sidecar, read back exactly;
schemas 1 to 3 kept."""

import gzip
import json

import pytest

from report_records import M, record, save, save_schema1, zone_record, zone_sized_pairs
from vinebench import results
from vinebench.errors import RecordError


def test_a_record_and_its_sidecar_read_back_as_the_run_made_it(tmp_path):
    rec = zone_record()
    path = save(tmp_path, rec)
    (sidecar,) = results.detail_files(path)
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == results.SCHEMA_VERSION == 4
    assert doc["detail"]["file"] == sidecar.name and sidecar.name.startswith("scan_context.detail-")
    assert all("pairs" not in split for split in doc["splits"])
    assert doc["recall_at"] == rec["recall_at"] and doc["recall_at_1pct"] == 87.5
    kept = json.loads(gzip.decompress(sidecar.read_bytes()))
    assert kept["splits"][0]["pairs"][0]["first_hit"] == [0, 0, 1, M]
    assert results.load(path) == rec
    assert results.load(path)["splits"][0]["pairs"][0]["recall_at"][:2] == [50.0, 75.0]


def test_prefix_ranks_are_kept_per_pair(tmp_path):
    rec = record("minkunext_vine", "tempo_livox_run2_months",
                 {"february": [("feb", [0, 1], 100, {64: [1, 1], 192: [0, 1]})]}, nested=(64, 192))
    path = save(tmp_path, rec)
    (sidecar,) = results.detail_files(path)
    kept = json.loads(gzip.decompress(sidecar.read_bytes()))["splits"][0]["pairs"][0]
    assert kept["prefix_first_hit"] == {"64": [1, 1]}  # the full size's ranks are first_hit
    loaded = results.load(path)
    assert loaded == rec
    assert loaded["splits"][0]["pairs"][0]["prefix_first_hit"] == {"64": [1, 1], "192": [0, 1]}
    assert loaded["prefixes"]["64"]["recall_at"][0] == 0.0 == rec["prefixes"]["64"]["recall_at"][0]


def test_a_zone_record_of_2550_pairs_stays_small(tmp_path):
    rec = record("scan_context", "tempo_livox_zones", {"tempo_livox_zones": zone_sized_pairs(32)})
    path = save(tmp_path, rec)
    size = path.stat().st_size + sum(p.stat().st_size for p in results.detail_files(path))
    inline = len(json.dumps(rec, indent=1))  # schema 1 kept every pair's metrics in the JSON
    assert inline > 1_000_000 and size < 120_000, (inline, size)
    assert results.load(path) == rec


def test_saving_again_replaces_the_sidecar_and_keeps_one(tmp_path):
    path = save(tmp_path, zone_record())
    first = results.detail_files(path)
    save(tmp_path, zone_record())  # the same detail: the same file
    assert results.detail_files(path) == first
    save(tmp_path, record("scan_context", "tempo_livox_zones", {"tempo_livox_zones": [("a", [3], 9)]}))
    (second,) = results.detail_files(path)
    assert second != first[0] and results.load(path)["recall_at"][0] == 0.0


def test_a_missing_or_damaged_sidecar_is_an_error_naming_it(tmp_path):
    path = save(tmp_path, zone_record())
    (sidecar,) = results.detail_files(path)
    data = sidecar.read_bytes()
    sidecar.write_bytes(data[:-8] + b"\0" * 8)
    with pytest.raises(RecordError, match=f"detail file {sidecar} of record {path} is damaged"):
        results.load(path)
    sidecar.unlink()
    with pytest.raises(RecordError, match=f"record {path}: its detail file {sidecar} is missing"):
        results.load(path)
    # A sidecar whose checksum fits but whose content is another record's.
    other = zone_record()
    other["splits"][0]["label"] = "another split"
    other_path = save(tmp_path / "other", other)
    (other_sidecar,) = results.detail_files(other_path)
    sidecar.write_bytes(other_sidecar.read_bytes())
    doc = json.loads(path.read_text())
    doc["detail"]["sha256"] = json.loads(other_path.read_text())["detail"]["sha256"]
    path.write_text(json.dumps(doc))
    with pytest.raises(RecordError, match="damaged .its splits are not the record's"):
        results.load(path)


def test_schema_1_records_still_load_without_ranks(tmp_path):
    rec = zone_record()
    path = save_schema1(tmp_path, rec)
    old = results.load(path)
    assert old["schema_version"] == 1 and old["recall_at"] == rec["recall_at"]
    assert "first_hit" not in old["splits"][0]["pairs"][0]
    with pytest.raises(RecordError, match="only schema_version 4 is written"):
        results.save(tmp_path / "again.json", old)
    doc = json.loads(path.read_text())
    doc["schema_version"] = 5
    path.write_text(json.dumps(doc))
    with pytest.raises(RecordError, match="schema_version 5, this vinebench reads 1, 2, 3, 4: upgrade"):
        results.load(path)


def test_iter_records_reads_sidecars_and_passes_bad_files_on(tmp_path):
    save(tmp_path, zone_record())
    save(tmp_path, zone_record("random"))
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(RecordError, match="junk.json is not valid JSON"):
        list(results.iter_records(tmp_path))
    bad = []
    found = list(results.iter_records(tmp_path, on_error=lambda p, e: bad.append(p.name)))
    assert [r["method"]["spec"] for _, r in found] == ["random", "scan_context"]
    assert all("first_hit" in r["splits"][0]["pairs"][0] for _, r in found)
    assert bad == ["junk.json"]


def test_a_failed_write_of_the_record_leaves_no_sidecar(tmp_path, monkeypatch):
    def full_disk(path, text):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results, "atomic_write_text", full_disk)
    with pytest.raises(OSError):
        save(tmp_path, zone_record())
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []
