"""Recipes: per-method settings, schedules, overrides, and what a record keeps of them."""

from __future__ import annotations

import json

import pytest

from vinebench.errors import VinebenchError
from vinebench.train.recipes import (RECIPES, Recipe, Schedule, TrainSettings, recipe)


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


def test_paper_has_no_settings_for_an_unlisted_method():
    with pytest.raises(VinebenchError, match="recipe 'paper' has no settings for method 'my_net'"):
        recipe("paper").plan("my_net")
    assert recipe("cpu").plan("my_net").settings == RECIPES["cpu"].default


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


def test_a_method_plugs_in_its_own_settings():
    pnv = TrainSettings(epochs=20, batch_size=4, chunk=4, lr=5e-5, weight_decay=0.0,
                        schedule=Schedule("step", gamma=0.9, every=5, floor=1e-5))
    r = Recipe("paper", "with a point-based method", seed=42, methods=(("pointnetvlad", pnv),))
    assert r.plan("pointnetvlad+variant").settings is pnv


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
