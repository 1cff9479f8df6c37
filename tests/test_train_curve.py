"""The training curve, the validation slice and trainings continued to a larger budget."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vinebench.data.store import DatasetStore
from vinebench.registry import protocol
from vinebench.train import checkpoint as ckpt
from vinebench.train.cells import distinct_training_sets, plan_for, resume_plan, trainable_method
from vinebench.train.modelstore import STATE_FILE, ModelStore
from vinebench.train.recipes import RecipeError
from vinebench.train.trainer import model_key, train, training_curve
from vinebench.train.validation import ValidationError, ValidationSlice, hold_out, recall, slice_items

from trainfixtures import line_store

pytestmark = [pytest.mark.usefixtures("torch_one_thread"), pytest.mark.integration]
PROTOCOL = "tempo_livox_zones"
QUIET = {"quiet": True, "say": lambda s: None}


@pytest.fixture
def store(tmp_path) -> DatasetStore:
    return DatasetStore.open(line_store(tmp_path / "store"))


def only_set(store):
    (cells,) = distinct_training_sets(protocol(PROTOCOL), store)
    return cells.data


def smoke(epochs=1, **kw):
    return plan_for("minkloc3dv2", "smoke", "cpu", epochs=epochs, batch_size=8, **kw)


def test_the_slice_is_spread_evenly_and_held_out(store):
    assert slice_items(10, 4).tolist() == [1, 3, 6, 8]
    data = only_set(store)
    rest, vs = hold_out(data, 6)
    assert len(rest) == len(data) - 6
    assert not set(rest.scan_ids) & set(data.scan_ids[vs.items])
    assert set(vs.runs.tolist()) == set(data.runs.tolist())  # both runs are in the slice
    with pytest.raises(ValidationError, match="at most half"):
        hold_out(data, len(data))


def test_validation_recall_is_the_protocol_recall_of_the_slice():
    # Run a: places at 0 m and 20 m, run b at 1 m and 21 m; 1-D descriptors 0, 10 (a), 9, 10.5 (b).
    # a's queries: 0 -> b's 9 (at 1 m: hit), 10 -> b's 10.5 (hit); b's: 9 -> a's 10 (miss),
    # 10.5 -> a's 10 (hit). Run a 100 %, run b 50 %: 75 % unweighted; 1 % of 2 scans is the top 1.
    vs = ValidationSlice(np.arange(4), np.array([[0, 0], [20, 0], [1, 0], [21, 0]], float),
                         np.array(["a", "a", "b", "b"], dtype=object), 5.0)
    desc = np.array([[0, 0], [10, 0], [9, 0], [10.5, 0]], np.float32)
    score = recall(vs, desc, "euclidean")
    assert score.recall_at_1 == pytest.approx(75.0) and score.queries == 4
    assert score.recall_at_1pct == pytest.approx(75.0)


def test_a_plan_without_a_slice_keeps_its_old_key():
    plan = smoke()
    assert "validation" not in plan.to_json()["settings"]
    assert plan.with_overrides(validation=0).hash() == plan.hash()
    held = plan.with_overrides(validation=6)
    assert held.to_json()["settings"]["validation"] == 6 and held.hash() != plan.hash()
    with pytest.raises(RecipeError, match="at least 2"):
        plan.with_overrides(validation=1)


def test_the_curve_is_recorded_from_start_to_end(store, tmp_path):
    models = ModelStore(tmp_path / "models")
    data = only_set(store)
    plan = smoke(epochs=2, validation=6)
    model = train(trainable_method("minkloc3dv2", "cpu"), store, data, plan, models=models, **QUIET)
    rec = json.loads((model.folder / "model.json").read_text())
    curve = rec["curve"]
    assert [p["steps"] for p in curve] == [0, *np.cumsum([h["batches"] for h in rec["history"]])]
    assert curve[0]["loss"] is None and curve[-1]["clouds"] == rec["clouds_seen"] > 0
    assert all(0 <= p["val_recall_at_1"] <= p["val_recall_at_1pct"] <= 100 for p in curve)
    assert rec["validation"]["scans"] == 6 and "held out" in rec["validation"]["rule"]
    assert rec["split"]["hash"] == data.hash() == model.key.split_hash  # the split, not its rest
    assert model.sha256 != train(trainable_method("minkloc3dv2", "cpu"), store, data, smoke(2),
                                 models=models, **QUIET).sha256  # the slice changes what it learns


def test_a_curve_is_rebuilt_from_an_old_history():
    history = [{"epoch": 1, "batches": 2, "elements": 16, "loss": 0.5, "seconds": 1.5},
               {"epoch": 2, "batches": 3, "elements": 20, "loss": 0.25, "seconds": 2.0}]
    curve = training_curve(history)
    assert [(p["clouds"], p["steps"], p["loss"], p["seconds"]) for p in curve] == [
        (0, 0, None, 0.0), (16, 2, 0.5, 1.5), (36, 5, 0.25, 3.5)]
    assert all(p["val_recall_at_1"] is None for p in curve)


def test_a_longer_plan_continues_the_kept_model_and_ends_as_from_scratch(store, tmp_path):
    data = only_set(store)
    short, long = smoke(1, validation=6), smoke(1, validation=6).continued(3)
    models = ModelStore(tmp_path / "models")
    first = train(trainable_method("minkloc3dv2", "cpu"), store, data, short, models=models, **QUIET)
    assert (first.folder / STATE_FILE).is_file()
    lines = []
    continued = train(trainable_method("minkloc3dv2", "cpu"), store, data, long, models=models,
                      quiet=True, say=lines.append)
    assert "continuing the 1-epoch model" in lines[0]
    assert continued.record["continued_from"]["sha256"] == first.sha256
    assert len(continued.record["curve"]) == 4  # the start and three epochs
    scratch = train(trainable_method("minkloc3dv2", "cpu"), store, data, long,
                    models=ModelStore(tmp_path / "scratch"), **QUIET)
    assert scratch.sha256 == continued.sha256
    assert scratch.record["curve"][1:] == [
        {**p, "seconds": q["seconds"]} for p, q in zip(continued.record["curve"][1:],
                                                       scratch.record["curve"][1:])]


def test_resume_with_more_epochs_picks_the_continuation_or_the_interrupted_run(store, tmp_path):
    data, method = only_set(store), trainable_method("minkloc3dv2", "cpu")
    models = ModelStore(tmp_path / "models")
    recipe = plan_for("minkloc3dv2", "cpu", "cpu")   # milestones, so --epochs stretches them
    stretched = plan_for("minkloc3dv2", "cpu", "cpu", epochs=6)
    continued = plan_for("minkloc3dv2", "cpu", "cpu", epochs=6, continued=True)
    assert stretched.settings.schedule != continued.settings.schedule == recipe.settings.schedule
    assert continued.continues(recipe.to_json()) and not stretched.continues(recipe.to_json())
    assert resume_plan(method, data, stretched, continued, models) is stretched  # nothing kept
    key = model_key(method, data, recipe)
    models.publish(key, {"w": torch.zeros(1)}, {"plan": recipe.to_json()})
    assert resume_plan(method, data, stretched, continued, models) is continued
    ckpt.save(models.checkpoint(model_key(method, data, stretched)), {"identity": {}})
    assert resume_plan(method, data, stretched, continued, models) is stretched


def test_a_kept_model_without_its_state_is_trained_again_from_the_start(store, tmp_path):
    data = only_set(store)
    models = ModelStore(tmp_path / "models")
    first = train(trainable_method("minkloc3dv2", "cpu"), store, data, smoke(1), models=models,
                  **QUIET)
    (first.folder / STATE_FILE).unlink()  # as a model published before states were kept
    lines = []
    longer = train(trainable_method("minkloc3dv2", "cpu"), store, data, smoke(1).continued(2),
                   models=models, quiet=True, say=lines.append)
    assert "has no state.pth" in lines[0] and "continued_from" not in longer.record
    assert [p["clouds"] for p in longer.record["curve"][:2]] == [p["clouds"] for p in first.record["curve"]]


def test_a_training_with_a_slice_stopped_after_an_epoch_resumes_to_the_same_model(
        store, tmp_path, monkeypatch):
    data, plan = only_set(store), smoke(2, validation=6)
    whole = train(trainable_method("minkloc3dv2", "cpu"), store, data, plan,
                  models=ModelStore(tmp_path / "whole"), **QUIET)
    real_save = ckpt.save

    def save_then_stop(path, state):
        real_save(path, state)
        if path.name == "checkpoint.pth":
            raise KeyboardInterrupt

    monkeypatch.setattr(ckpt, "save", save_then_stop)
    models = ModelStore(tmp_path / "stopped")
    with pytest.raises(KeyboardInterrupt):
        train(trainable_method("minkloc3dv2", "cpu"), store, data, plan, models=models, **QUIET)
    monkeypatch.setattr(ckpt, "save", real_save)
    assert models.checkpoint(model_key(trainable_method("minkloc3dv2", "cpu"), data, plan)).exists()
    resumed = train(trainable_method("minkloc3dv2", "cpu"), store, data, plan, models=models,
                    resume=True, **QUIET)
    assert resumed.sha256 == whole.sha256
    drop = lambda curve: [{k: v for k, v in p.items() if k != "seconds"} for p in curve]  # noqa: E731
    assert drop(resumed.record["curve"]) == drop(whole.record["curve"])


def test_vinebench_train_prints_the_curve_and_refuses_a_bad_slice(store, tmp_path, capsys):
    from vinebench.cli import main

    args = ["train", "--method", "minkloc3dv2", "--protocol", PROTOCOL, "--data", str(store.root),
            "--recipe", "smoke", "--batch-size", "8", "--epochs", "1", "--out", str(tmp_path / "m"),
            "--quiet"]
    assert main([*args, "--validation", "6"]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if "val R@1%" in line)
    assert header.split() == ["clouds", "steps", "loss", "val", "R@1", "val", "R@1%", "seconds"]
    assert main([*args, "--validation", "1"]) == 2
    err = capsys.readouterr().err
    assert "validation slice of 1 scans: give at least 2" in err and err.count("\n") == 1
    assert main([*args, "--validation", "1000"]) == 2
    assert "hold out at most half" in capsys.readouterr().err
