"""`vinebench run` and `suite run` without --weights: the cell's model from the model store, trained
first when there is none, and the recipe and the weights' sha256 in the record."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vinebench.errors import VinebenchError
from vinebench.hashing import file_hash
from vinebench.runner import RunOptions, run

from trainfixtures import line_store

pytestmark = [pytest.mark.usefixtures("torch_one_thread"), pytest.mark.integration]


def options(data, tmp_path, lines, **kw) -> RunOptions:
    return RunOptions(**{"method": "minkloc3dv2", "protocol": "tempo_livox_zones", "data": data,
                         "out": tmp_path / "out", "quiet": True, "cache": False, "recipe": "smoke",
                         "epochs": 1, "batch_size": 16, "models": tmp_path / "models",
                         "say": lines.append, **kw})


def test_a_run_trains_the_cells_model_once_and_records_it(tmp_path):
    data = line_store(tmp_path / "store")
    lines: list[str] = []
    first = run(options(data, tmp_path, lines))
    assert any("training it" in line for line in lines)
    training = first.record["training"]
    assert training["recipe"] == "smoke" and training["plan"]["settings"]["epochs"] == 1
    (model,) = training["models"]
    assert model["cells"] == ["tempo_livox_zones"]
    assert model["folder"].startswith("minkloc3dv2/smoke-seed42-")  # inside the model store
    weights = tmp_path / "models" / model["folder"] / "model.pth"
    assert file_hash(weights, 64) == model["sha256"]
    assert first.record["method"]["weights_hash"] == model["sha256"][:32]
    assert first.record["timings"]["train_s"] > 0

    lines.clear()
    again = run(options(data, tmp_path, lines, overwrite="always"))
    assert not any("training it" in line for line in lines)
    assert any("the kept model" in line for line in lines)
    assert again.record["recall_at"] == first.record["recall_at"]
    assert again.record["training"]["models"][0]["sha256"] == model["sha256"]
    # the same numbers as a run given the model's weights
    given = run(options(data, tmp_path, lines, out=tmp_path / "given", weights=weights,
                        recipe="auto", epochs=None, batch_size=None))
    assert given.record["recall_at"] == first.record["recall_at"] and "training" not in given.record


def test_a_record_of_another_dataset_is_refused_before_its_model_is_trained(tmp_path):
    from vinebench.errors import RecordError

    data = line_store(tmp_path / "store")
    lines: list[str] = []
    path = run(options(data, tmp_path, lines, weights=None)).path
    rec = json.loads(path.read_text())
    rec["dataset"]["fingerprint"] = "0" * 32
    path.write_text(json.dumps(rec))
    models = tmp_path / "models"
    for kept in sorted(models.rglob("*"), reverse=True):
        kept.unlink() if kept.is_file() else kept.rmdir()
    lines.clear()
    with pytest.raises(RecordError, match=r"other inputs \(another --data store: the record's is "
                                          r"store \(fingerprint 0{32}\), this run's store "
                                          r"\(fingerprint [0-9a-f]{32}\)"):
        run(options(data, tmp_path, lines))
    assert not any("training it" in line for line in lines)
    assert not models.exists() or not any(models.rglob("model.pth"))


def test_another_input_or_recipe_setting_trains_another_model(tmp_path):
    lines: list[str] = []
    a = run(options(line_store(tmp_path / "a"), tmp_path, lines))
    b = run(options(line_store(tmp_path / "b", shift=0.5), tmp_path, lines, out=tmp_path / "o2"))
    c = run(options(line_store(tmp_path / "a2"), tmp_path, lines, out=tmp_path / "o3",
                    batch_size=8))
    keys = [r.record["training"]["models"][0]["key"] for r in (a, b, c)]
    assert len(set(keys)) == 3


def test_each_training_set_of_a_protocol_gets_its_own_model(tmp_path):
    from conftest import make_store

    xy = np.c_[405000.0 + 2.0 * np.arange(10), np.full(10, 5025000.0)]
    runs = {(f"2024-{m:02d}-10", r): xy + (0.3 if r == "run2" else 0.0)
            for m in (2, 3, 5, 6, 9) for r in ("run1", "run2")}
    data = make_store(tmp_path / "months", runs)
    lines: list[str] = []
    out = run(options(data, tmp_path, lines, protocol="tempo_livox_months", batch_size=4))
    models = out.record["training"]["models"]
    assert len(models) == 5 and len({m["sha256"] for m in models}) == 5
    assert models[1]["cells"] == [f"march->{m}" for m in
                                  ("february", "march", "may", "june_last", "september")]
    # each split was scored with its own model: as a run given that model's weights scores it
    for i in (0, 3):
        folder = tmp_path / "models" / models[i]["folder"]
        given = run(options(data, tmp_path, lines, protocol="tempo_livox_months",
                            out=tmp_path / f"given{i}", weights=folder / "model.pth",
                            recipe="auto", epochs=None, batch_size=None))
        by_label = {s["label"]: s for s in given.record["splits"]}
        for split in out.record["splits"]:
            if split["label"] in models[i]["cells"]:
                assert split["recall_at"] == by_label[split["label"]]["recall_at"]


def test_training_options_are_checked_before_the_data(tmp_path):
    absent = tmp_path / "no-store"
    cases = [({"recipe": "fast"}, "unknown recipe 'fast'"),
             ({"batch_size": 5}, "even number"),
             ({"epochs": 0}, "--epochs 0: give a positive number"),
             ({"method": "scan_context"}, "--recipe is for learned methods"),
             ({"weights": tmp_path / "w.pth"}, "--recipe trains a model, but --weights gives one")]
    import torch

    torch.save({}, tmp_path / "w.pth")
    for change, message in cases:
        with pytest.raises(VinebenchError, match=message):
            run(options(absent, tmp_path, [], **change))


def test_a_suite_trains_its_learned_cells(tmp_path, monkeypatch):
    from vinebench.protocols import suites
    from vinebench.suite import run_suite

    data = line_store(tmp_path / "store")
    monkeypatch.setitem(suites.SUITES, "mini", suites.Suite(
        "mini", "test grid", "none.csv", ("random", "minkloc3dv2"), ("tempo_livox_zones",)))
    training = {"recipe": "smoke", "epochs": 1, "batch_size": 16, "models": tmp_path / "models",
                "say": lambda s: None}
    outcomes = run_suite("mini", [data], tmp_path / "out", quiet=True, training=training)
    assert [o.status for o in outcomes] == ["done", "done"], [o.detail for o in outcomes]
    assert outcomes[1].record["training"]["recipe"] == "smoke"
    assert "training" not in outcomes[0].record
    record = json.loads((tmp_path / "out/tempo-vine/tempo_livox_zones/minkloc3dv2.json").read_text())
    assert record["training"]["models"][0]["sha256"] == outcomes[1].record["training"]["models"][0]["sha256"]


def test_a_learned_method_vinebench_cannot_train_is_a_missing_cell(tmp_path, monkeypatch):
    from typing import Protocol, runtime_checkable

    from vinebench.protocols import suites
    from vinebench.suite import run_suite

    @runtime_checkable
    class Never(Protocol):
        def a_method_no_class_has(self) -> None: ...

    monkeypatch.setattr("vinebench.runner.Trainable", Never)
    monkeypatch.setitem(suites.SUITES, "mini", suites.Suite(
        "mini", "test grid", "none.csv", ("minkloc3dv2",), ("tempo_livox_zones",)))
    (outcome,) = run_suite("mini", [line_store(tmp_path / "store")], tmp_path / "out", quiet=True)
    assert outcome.status == "missing"
    assert outcome.detail == "method 'minkloc3dv2' has no trained weights and vinebench cannot train it"
