"""Recipes: per-method settings, schedules, overrides, and what a record keeps of them."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from vinebench.errors import VinebenchError
from vinebench.methods.training import QuadrupletSettings, Schedule, TrainSettings
from vinebench.train.recipes import RECIPES, recipe


def test_paper_recipe_is_the_published_settings():
    vine = recipe("paper").plan("minkunext_vine")
    s = vine.settings
    assert (vine.seed, s.batch_size, s.epochs, s.lr, s.weight_decay) == (42, 2048, 200, 1e-3, 1e-4)
    assert s.schedule.milestones == (75, 150) and s.schedule.gamma == 0.1
    assert (s.loss.k, s.loss.tau, s.loss.matryoshka_weights) == (4, 0.01, (1.0, 0.5, 0.25))
    assert recipe("paper").plan("minkunext_vine+design7").settings == s
    mu = recipe("paper").plan("minkunext").settings
    assert (mu.epochs, mu.schedule.milestones, mu.chunk) == (400, (250, 350), 4)
    assert recipe("paper").plan("minkunext+design3").settings.epochs == 200  # the seed's ablations
    loc = recipe("paper").plan("minkloc3dv2").settings
    assert (loc.epochs, loc.schedule.milestones, loc.batch_size, loc.chunk) == (400, (250, 350), 2048, 128)


def test_auto_is_paper_on_cuda_and_cpu_elsewhere():
    assert recipe("auto", "cuda").name == "paper"
    assert recipe("auto", "cpu").name == "cpu"
    with pytest.raises(VinebenchError, match="unknown recipe 'fast': use one of auto, paper, cpu, smoke"):
        recipe("fast")


def test_paper_has_no_settings_for_a_method_that_declares_none(declared):
    with pytest.raises(VinebenchError, match="recipe 'paper' has no settings for method 'my_net' "
                                             r"\(its entry declares none\): use --recipe cpu"):
        recipe("paper").plan("my_net")
    assert recipe("cpu").plan("my_net").settings == RECIPES["cpu"].pairs
    assert recipe("smoke").plan("my_net").settings == RECIPES["smoke"].pairs


def test_schedules():
    multi = Schedule("multistep", (75, 150), 0.1)
    assert [multi.lr(1e-3, e) for e in (0, 74, 75, 149, 150, 199)] == pytest.approx(
        [1e-3, 1e-3, 1e-4, 1e-4, 1e-5, 1e-5])
    # PointNetVLAD's: x0.9 every 5 epochs, never below 1e-5
    step = Schedule("step", gamma=0.9, every=5, floor=1e-5)
    assert step.lr(5e-5, 4) == pytest.approx(5e-5) and step.lr(5e-5, 5) == pytest.approx(4.5e-5)
    assert step.lr(5e-5, 500) == 1e-5
    with pytest.raises(VinebenchError, match="schedule kind"):
        Schedule("cosine")


PNV = TrainSettings(epochs=20, batch_size=44, chunk=44, lr=5e-5, weight_decay=0.0,
                    schedule=Schedule("step", gamma=0.9, every=5, floor=1e-5),
                    quadruplets=QuadrupletSettings())


@pytest.fixture
def declared(monkeypatch):
    """Methods registered at runtime with the training their entries declare: `my_net` none,
    `my_tuple_net` paper settings on quadruplets and a smaller smoke chunk, `my_pair_net` its own
    cpu settings and, for its variant `long`, other paper settings."""
    from vinebench.methods import random_baseline
    from vinebench.registry import methods

    long = replace(PNV, epochs=40, quadruplets=None)
    entries = {
        "my_net": replace(random_baseline.ENTRY, training={}),
        "my_tuple_net": replace(random_baseline.ENTRY, training={"paper": PNV,
                                                                 "smoke": {"chunk": 2}}),
        "my_pair_net": replace(random_baseline.ENTRY, variants={"long": {}},
                               training={"paper": replace(PNV, quadruplets=None),
                                         "cpu": replace(PNV, quadruplets=None, epochs=1)},
                               variant_training={"long": {"paper": long}}),
    }
    for name, entry in entries.items():
        monkeypatch.setattr(random_baseline, f"TEST_{name.upper()}", entry, raising=False)
        methods.register(name, f"vinebench.methods.random_baseline:TEST_{name.upper()}", "tests")
    yield entries
    for name in entries:
        methods.unregister(name)


def test_a_method_declares_its_own_settings(declared):
    assert recipe("paper").plan("my_tuple_net").settings is PNV
    assert recipe("cpu").plan("my_tuple_net").settings == RECIPES["cpu"].tuples  # derived
    smoke = recipe("smoke").plan("my_tuple_net").settings
    assert smoke == replace(RECIPES["smoke"].tuples, chunk=2)  # the shared schedule, changed
    assert recipe("paper").plan("my_pair_net").settings.epochs == 20
    assert recipe("paper").plan("my_pair_net+long").settings.epochs == 40
    assert recipe("cpu").plan("my_pair_net+long").settings.epochs == 1  # the entry's own cpu
    assert recipe("smoke").plan("my_pair_net").settings == RECIPES["smoke"].pairs
    assert recipe("auto", "cuda").plan("my_tuple_net").settings is PNV


def test_a_change_to_a_setting_that_does_not_exist_is_refused(declared, monkeypatch):
    from vinebench.methods import random_baseline

    monkeypatch.setattr(random_baseline, "TEST_MY_NET",
                        replace(declared["my_net"], training={"cpu": {"epoch": 2}}))
    from vinebench.registry import methods

    methods.unregister("my_net")
    methods.register("my_net", "vinebench.methods.random_baseline:TEST_MY_NET", "tests")
    with pytest.raises(VinebenchError, match=r"method 'my_net' changes \['epoch'\] of recipe "
                                             "'cpu': TrainSettings has no such setting"):
        recipe("cpu").plan("my_net")


def test_overrides_stretch_the_milestones_and_change_the_plan_hash():
    base = recipe("paper").plan("minkunext_vine")
    short = base.with_overrides(epochs=100, batch_size=64, seed=7)
    assert short.settings.epochs == 100 and short.settings.schedule.milestones == (38, 75)
    assert short.settings.batch_size == 64 and short.seed == 7
    assert short.hash() != base.hash() and base.with_overrides().hash() == base.hash()
    doc = short.to_json()
    assert json.loads(json.dumps(doc)) == doc and doc["recipe"] == "paper"
    assert doc["settings"]["schedule"]["milestones"] == [38, 75]
    with pytest.raises(VinebenchError, match="even number"):
        base.with_overrides(batch_size=7)
