"""Suites with several training seeds or budgets: one record each, side by side, resumable."""

from __future__ import annotations

import pytest

from vinebench.errors import VinebenchError
from vinebench.protocols import suites
from vinebench.suite import cell_variants, run_suite, suite_status

from trainfixtures import line_store

pytestmark = [pytest.mark.usefixtures("torch_one_thread"), pytest.mark.integration]
FOLDER = "tempo-vine/tempo_livox_zones"


def training(tmp_path, **kw) -> dict:
    return {"recipe": "smoke", "batch_size": 16, "models": tmp_path / "models", "say": lambda s: None,
            **kw}


def test_the_variants_of_a_cell():
    seeds = suites.Suite("s", "", "none.csv", ("minkloc3dv2",), ("blt_zones",), seeds=(42, 7))
    assert cell_variants(seeds, "minkloc3dv2", {}) == [("seed 42", {"train_seed": 42}),
                                                       ("seed 7", {"train_seed": 7})]
    budgets = suites.Suite("b", "", "none.csv", ("minkloc3dv2",), ("blt_zones",), budgets=(1, 3))
    # the smoke recipe trains 2 epochs: 3x continues it to 6
    assert cell_variants(budgets, "minkloc3dv2", {"recipe": "smoke"}) == [
        ("2 epochs", {}), ("6 epochs", {"epochs": 6, "continued": True})]
    with pytest.raises(VinebenchError, match="leave out --seed"):
        cell_variants(seeds, "minkloc3dv2", {"train_seed": 3})
    with pytest.raises(VinebenchError, match="leave out --epochs"):
        cell_variants(budgets, "minkloc3dv2", {"epochs": 3})


def test_each_seed_gets_its_own_record_and_model(tmp_path, monkeypatch):
    data = line_store(tmp_path / "store")
    monkeypatch.setitem(suites.SUITES, "mini", suites.Suite(
        "mini", "test grid", "none.csv", ("minkloc3dv2",), ("tempo_livox_zones",), seeds=(42, 5)))
    outcomes = run_suite("mini", [data], tmp_path / "out", quiet=True,
                         training=training(tmp_path, epochs=1))
    assert [(o.variant, o.status) for o in outcomes] == [("seed 42", "done"), ("seed 5", "done")]
    assert [o.path.name for o in outcomes] == ["minkloc3dv2.json", "minkloc3dv2-seed5.json"]
    assert [o.record["training"]["seed"] for o in outcomes] == [42, 5]
    assert len({o.record["training"]["models"][0]["sha256"] for o in outcomes}) == 2
    states = suite_status("mini", tmp_path / "out")
    assert [(s.variant, s.state) for s in states] == [("seed 42", "done"), ("seed 5", "done")]
    again = run_suite("mini", [data], tmp_path / "out", quiet=True,
                      training=training(tmp_path, epochs=1))
    assert [o.status for o in again] == ["reused", "reused"]


def test_a_budget_continues_the_recipes_model(tmp_path, monkeypatch):
    data = line_store(tmp_path / "store")
    monkeypatch.setitem(suites.SUITES, "mini", suites.Suite(
        "mini", "test grid", "none.csv", ("minkloc3dv2",), ("tempo_livox_zones",), budgets=(1, 2)))
    outcomes = run_suite("mini", [data], tmp_path / "out", quiet=True, training=training(tmp_path))
    assert [o.status for o in outcomes] == ["done", "done"], [o.detail for o in outcomes]
    assert [o.path.name for o in outcomes] == ["minkloc3dv2.json", "minkloc3dv2-epochs4.json"]
    short, long = (o.record["training"] for o in outcomes)
    assert long["plan"]["settings"]["epochs"] == 4
    assert long["models"][0]["continued_from"]["sha256"] == short["models"][0]["sha256"]
    assert long["clouds_seen"] == long["curve"][-1]["clouds"] > short["clouds_seen"] > 0
    assert long["curve"][:3] == short["curve"]  # its first two epochs are the recipe's model's
