"""The trainer and the model store: keys, reuse, records, checkpoints, and `vinebench train` errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from vinebench.cli import main
from vinebench.data.store import DatasetStore
from vinebench.hashing import file_hash
from vinebench.registry import protocol
from vinebench.train import checkpoint as ckpt
from vinebench.train.cells import distinct_training_sets, plan_for, train_protocol, trainable_method
from vinebench.train.modelstore import ModelStore, ModelStoreError
from vinebench.train.trainer import model_key, train

from trainfixtures import FAST, line_store

pytestmark = pytest.mark.usefixtures("torch_one_thread")
PROTOCOL = "tempo_livox_zones"


@pytest.fixture
def store(tmp_path) -> DatasetStore:
    return DatasetStore.open(line_store(tmp_path / "store"))


def quick_plan(spec="minkloc3dv2", **kw):
    return plan_for(spec, "smoke", "cpu", batch_size=8, **{"epochs": 2, **kw})


def only_set(store):
    (cells,) = distinct_training_sets(protocol(PROTOCOL), store)
    return cells.data


def test_training_publishes_a_model_with_its_record_and_reuses_it(store, tmp_path):
    models = ModelStore(tmp_path / "models")
    method = trainable_method("minkloc3dv2", "cpu")
    data, plan = only_set(store), quick_plan()
    lines = []
    model = train(method, store, data, plan, models=models, quiet=True, say=lines.append)
    assert not model.reused and lines and str(model.folder) in lines[0]
    assert model.weights.is_file() and not models.checkpoint(model.key).exists()
    rec = json.loads((model.folder / "model.json").read_text())
    assert rec["weights"]["sha256"] == model.sha256
    assert file_hash(model.weights) == model.sha256[:32]
    assert rec["plan"] == plan.to_json() and rec["split"]["hash"] == data.hash()
    assert rec["method"]["config"] == method.model_config() and "device" not in rec["method"]["config"]
    assert [h["epoch"] for h in rec["history"]] == [1, 2] and rec["history"][0]["loss"] > 0
    assert model.folder.relative_to(models.root).parts[0] == "minkloc3dv2"
    # the weights load into a fresh method, as `vinebench run --weights` loads them
    fresh = trainable_method("minkloc3dv2", "cpu")
    fresh.load_weights(model.weights)
    assert fresh.weights_hash == model.sha256[:32]
    clouds = [store.cloud(i) for i in range(3)]
    assert np.isfinite(fresh.embed(clouds)).all()
    again = train(trainable_method("minkloc3dv2", "cpu"), store, data, plan, models=models,
                  quiet=True, say=lines.append)
    assert again.reused and again.sha256 == model.sha256 and len(lines) == 1


def test_the_key_follows_config_split_recipe_and_seed(store, tmp_path):
    method = trainable_method("minkloc3dv2", "cpu")
    data, plan = only_set(store), quick_plan()
    key = model_key(method, data, plan)
    assert model_key(trainable_method("minkloc3dv2", "auto"), data, plan) == key  # device: no
    assert model_key(method, data, plan.with_overrides(seed=1)).folder != key.folder
    assert model_key(method, data, plan.with_overrides(epochs=3)).digest != key.digest
    raw = trainable_method("minkloc3dv2+raw", "cpu")
    assert model_key(raw, data, quick_plan("minkloc3dv2+raw")).config_hash != key.config_hash
    moved = DatasetStore.open(line_store(tmp_path / "moved", shift=0.5))
    assert model_key(method, only_set(moved), plan).split_hash != key.split_hash


def test_a_damaged_model_is_refused(store, tmp_path):
    models = ModelStore(tmp_path / "models")
    method, data, plan = trainable_method("minkloc3dv2", "cpu"), only_set(store), quick_plan(epochs=1)
    model = train(method, store, data, plan, models=models, quiet=True, say=lambda s: None)
    model.weights.write_bytes(model.weights.read_bytes()[:-10])
    with pytest.raises(ModelStoreError, match="does not match the sha256"):
        models.lookup(model.key)


def test_a_leftover_checkpoint_needs_resume_and_must_match(store, tmp_path):
    models = ModelStore(tmp_path / "models")
    data, plan = only_set(store), quick_plan()
    method = trainable_method("minkloc3dv2", "cpu")
    key = model_key(method, data, plan)
    path = models.checkpoint(key)
    ckpt.save(path, {"identity": {"method": "minkunext_vine", "config_hash": "x", "split_hash": "y",
                                  "plan_hash": "z"}})
    with pytest.raises(ckpt.ResumeError, match="pass --resume to continue it"):
        train(method, store, data, plan, models=models, quiet=True, say=lambda s: None)
    with pytest.raises(ckpt.ResumeError, match="belongs to another training") as info:
        train(method, store, data, plan, models=models, resume=True, quiet=True, say=lambda s: None)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
    path.write_bytes(b"junk")
    with pytest.raises(ckpt.ResumeError, match="unreadable"):
        train(method, store, data, plan, models=models, resume=True, quiet=True, say=lambda s: None)


def test_one_model_per_distinct_training_set(tmp_path):
    from conftest import make_store

    xy = np.c_[405000.0 + 2.0 * np.arange(10), np.full(10, 5025000.0)]
    runs = {(f"2024-{m:02d}-10", r): xy + (0.3 if r == "run2" else 0.0)
            for m in (2, 3, 5, 6, 9) for r in ("run1", "run2")}
    store = DatasetStore.open(make_store(tmp_path / "months", runs))
    out = train_protocol("minkloc3dv2", "tempo_livox_months", store, recipe="smoke", epochs=1,
                         batch_size=4, device="cpu", models=ModelStore(tmp_path / "m"),
                         quiet=True, say=lambda s: None)
    assert len(out) == 5 and len({o.model.folder for o in out}) == 5
    assert out[0].cells == tuple(f"february->{m}" for m in
                                 ("february", "march", "may", "june_last", "september"))


def run_cli(*args) -> tuple[int, str]:
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(list(args))
    return code, err.getvalue()


def test_cli_errors_are_one_line(store, tmp_path):
    data = str(store.root)
    cases = [
        (["--method", "scan_context"], "method 'scan_context' is handcrafted: it has nothing to train"),
        (["--method", "minkloc3dv2", "--recipe", "fast"], "unknown recipe 'fast'"),
        (["--method", "minkloc3dv2", "--epochs", "0"], "--epochs 0: give a positive number"),
        (["--method", "minkloc3dv2", "--recipe", "paper", "--batch-size", "5"], "even number"),
    ]
    for extra, message in cases:
        code, err = run_cli("train", "--protocol", PROTOCOL, "--data", data, "--quiet",
                            "--out", str(tmp_path / "m"), *extra)
        assert code == 2 and message in err, err
        assert err.count("\n") == 1


def test_cli_refuses_a_split_without_positive_pairs(tmp_path):
    from conftest import make_store
    from vinebench.protocols.catalogue import TEMPO_ZONE_CENTRES

    cx, cy = TEMPO_ZONE_CENTRES[0]
    sparse = np.c_[np.full(12, cx), cy - 150 + 20.0 * np.arange(12)]  # 20 m apart, one run
    root = make_store(tmp_path / "sparse", {("2024-02-15", "run1"): sparse,
                                            ("2024-02-15", "run2"): sparse + [0.0, 150.0]})
    code, err = run_cli("train", "--method", "minkloc3dv2", "--protocol", PROTOCOL, "--data",
                        str(root), "--recipe", "smoke", "--quiet", "--out", str(tmp_path / "m"))
    assert code == 2 and "within the positive radius 7 m" in err and err.count("\n") == 1


def test_python_dash_m_vinebench_train_shows_its_options():
    out = subprocess.run([sys.executable, "-m", "vinebench", "train", "--help"], check=True,
                         capture_output=True, text=True).stdout
    for flag in ("--method", "--protocol", "--data", "--preset", "--recipe", "--epochs",
                 "--batch-size", "--seed", "--device", "--out", "--resume", "--quiet"):
        assert flag in out
