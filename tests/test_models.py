"""Trained models as first-class: `train --models DIR`, `run` / `suite run --models DIR` find the
model trained there by its key or fail naming the train command, and `models list` shows them."""

from __future__ import annotations

import json

import pytest

from vinebench.cli import main
from vinebench.data.store import DatasetStore
from vinebench.registry import protocol
from vinebench.train.cells import distinct_training_sets, plan_for, trainable_method
from vinebench.train.modelstore import ModelStore
from vinebench.train.trainer import model_key

from trainfixtures import line_store

pytestmark = pytest.mark.usefixtures("torch_one_thread")
PROTOCOL = "tempo_livox_zones"
SETTINGS = ["--recipe", "smoke", "--epochs", "1", "--batch-size", "16"]


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("vinebench: error: "), err
    return lines[0]


def publish(root, store: DatasetStore, seed: int | None = None):
    """A model of minkloc3dv2 under SETTINGS (its untrained network: no training needed to be
    found), kept in the model store `root` as `vinebench train` keeps one."""
    method = trainable_method("minkloc3dv2", "cpu")
    method.initialise(0)
    (cells,) = distinct_training_sets(protocol(PROTOCOL), store)
    plan = plan_for("minkloc3dv2", "smoke", "cpu", epochs=1, batch_size=16, seed=seed)
    record = {"split": cells.data.describe(), "plan": plan.to_json(), "train_seconds": 12.0,
              "dataset": {"name": store.dataset, "fingerprint": store.fingerprint,
                          "synthetic": store.synthetic},
              "trained_for": {"protocol": PROTOCOL, "cells": list(cells.cells)}}
    return ModelStore(root).publish(model_key(method, cells.data, plan),
                                    method.network.state_dict(), record)


@pytest.fixture
def store(tmp_path) -> DatasetStore:
    return DatasetStore.open(line_store(tmp_path / "store"))


def test_a_run_with_models_uses_the_model_kept_there_and_trains_nothing(capsys, store, tmp_path):
    model = publish(tmp_path / "models", store)
    code, out, err = cli(capsys, "run", "--method", "minkloc3dv2", "--protocol", PROTOCOL,
                         "--data", store.root, "--out", tmp_path / "out", "--no-cache", "--quiet",
                         *SETTINGS, "--models", tmp_path / "models")
    assert code == 0, err
    assert "training" not in out and f"the kept model {model.weights}" in out
    (path,) = (tmp_path / "out").rglob("minkloc3dv2.json")
    doc = json.loads(path.read_text())
    (used,) = doc["training"]["models"]
    assert used["sha256"] == model.sha256 and used["folder"] == model.key.folder
    assert doc["method"]["weights_hash"] == model.sha256[:32]


def test_a_model_of_another_seed_is_not_used_and_the_error_quotes_the_train_command(
        capsys, store, tmp_path):
    publish(tmp_path / "models", store, seed=7)
    code, _, err = cli(capsys, "run", "--method", "minkloc3dv2", "--protocol", PROTOCOL,
                       "--data", store.root, "--out", tmp_path / "out", "--no-cache", "--quiet",
                       *SETTINGS, "--models", tmp_path / "models")
    line = one_line(err)
    assert code == 2 and "no model minkloc3dv2 (recipe smoke, seed 42)" in line
    assert "holds 1 other minkloc3dv2 model(s)" in line and "seed 7" in line
    assert (f"train it with `vinebench train --method minkloc3dv2 --protocol {PROTOCOL} --data "
            f"{store.root} --recipe smoke --epochs 1 --batch-size 16 --models "
            f"{tmp_path / 'models'}`") in line
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").rglob("*.json"))
    assert not list((tmp_path / "models").glob("minkloc3dv2/*-seed42-*"))  # nothing trained


def test_a_missing_or_empty_models_folder_fails_before_the_twin_is_built(capsys, tmp_path,
                                                                         isolated_cache):
    base = ("run", "--method", "minkunext_vine", "--protocol", PROTOCOL, "--preset", "tiny",
            "--out", tmp_path / "out", "--quiet")
    code, _, err = cli(capsys, *base, "--models", tmp_path / "absent")
    line = one_line(err)
    assert code == 2 and f"--models {tmp_path / 'absent'}: no such folder" in line
    assert "`vinebench train --method minkunext_vine --protocol tempo_livox_zones --preset tiny " \
           f"--models {tmp_path / 'absent'}`" in line
    (tmp_path / "empty").mkdir()
    code, _, err = cli(capsys, *base, "--models", tmp_path / "empty")
    assert code == 2 and "holds no complete minkunext_vine model" in one_line(err)
    code, _, err = cli(capsys, "run", "--method", "scan_context", "--protocol", PROTOCOL,
                       "--preset", "tiny", "--out", tmp_path / "out", "--models", tmp_path)
    assert code == 2 and "--models is for learned methods" in one_line(err)
    code, _, err = cli(capsys, "suite", "run", "seed_spread", "--preset", "tiny", "--out",
                       tmp_path / "out", "--quiet", "--models", tmp_path / "absent")
    assert code == 2 and "no such folder" in one_line(err)
    assert not (isolated_cache / "synth").exists()  # none of them built the twin first


def test_train_refuses_bad_options_and_an_unwritable_models_folder_before_the_twin(
        capsys, tmp_path, isolated_cache):
    base = ("train", "--method", "minkloc3dv2", "--protocol", PROTOCOL, "--preset", "tiny",
            "--quiet")
    (tmp_path / "file").write_text("not a folder")
    cases = [(("--recipe", "fast"), "unknown recipe 'fast'"),
             (("--epochs", "0"), "--epochs 0: give a positive number"),
             (("--batch-size", "5"), "even number"),
             (("--validation", "1"), "validation slice of 1 scans"),
             (("--models", tmp_path / "file" / "models"), "--models")]
    for extra, needle in cases:
        code, _, err = cli(capsys, *base, *extra)
        assert code == 2 and needle in one_line(err), err
    assert not (isolated_cache / "synth").exists()


def test_models_list_shows_each_model_with_its_training_record(capsys, store, tmp_path):
    root = tmp_path / "models"
    model = publish(root, store)
    unfinished = root / "minkloc3dv2" / "smoke-seed3-0123456789abcdef"
    unfinished.mkdir()
    (unfinished / "checkpoint.pth").write_bytes(b"half")
    code, out, _ = cli(capsys, "models", "list", "--models", root)
    assert code == 0
    row = next(line for line in out.splitlines() if model.key.folder in line)
    for shown in ("minkloc3dv2", "smoke", "42", "tempo-vine", store.fingerprint[:12], PROTOCOL,
                  "12 s", model.sha256[:16]):
        assert shown in row, (shown, row)
    assert "smoke-seed3-0123456789abcdef (an unfinished training (resume it with --resume))" in out
    assert f"1 complete of 2 model folders in {root}" in out
    code, out, _ = cli(capsys, "models", "list", "--models", root, "--json")
    doc = json.loads(out)
    complete = [m for m in doc["models"] if m["complete"]]
    assert [m["folder"] for m in complete] == [model.key.folder]
    assert complete[0]["record"]["weights"]["sha256"] == model.sha256
    code, _, err = cli(capsys, "models", "list", "--models", tmp_path / "absent")
    assert code == 2 and "no such folder" in one_line(err)
    code, out, _ = cli(capsys, "models", "list")  # the default store: <cache>/models
    assert code == 0 and "no trained models in" in out and out.rstrip().endswith("trains one")


@pytest.mark.integration
def test_train_models_then_run_models_uses_the_trained_model(capsys, store, tmp_path):
    code, out, err = cli(capsys, "train", "--method", "minkloc3dv2", "--protocol", PROTOCOL,
                         "--data", store.root, "--quiet", *SETTINGS, "--models", tmp_path / "m")
    assert code == 0, err
    (kept,) = ModelStore(tmp_path / "m").kept()
    assert kept.summary()["protocol"] == PROTOCOL and kept.record["train_seconds"] > 0
    code, out, err = cli(capsys, "run", "--method", "minkloc3dv2", "--protocol", PROTOCOL,
                         "--data", store.root, "--out", tmp_path / "out", "--no-cache", "--quiet",
                         *SETTINGS, "--models", tmp_path / "m")
    assert code == 0, err
    assert "the kept model" in out and kept.record["weights"]["sha256"][:16] in out
    code, _, err = cli(capsys, "train", "--method", "minkloc3dv2", "--protocol", PROTOCOL,
                       "--data", store.root, "--quiet", *SETTINGS, "--out", tmp_path / "m")
    assert code == 0 and len(ModelStore(tmp_path / "m").kept()) == 1  # --out: the same store
