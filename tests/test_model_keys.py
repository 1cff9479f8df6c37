"""The keys that find kept models: a method's config hash, its training plan's hash under each
recipe, and the model folder of a training on the tiny twin. They are pinned to the values the
models in use were trained under (tests/data/model_keys.json), for every learned built-in spec:
a change that moves one of them loses every model trained before it."""

import json
from pathlib import Path

import pytest

from vinebench.hashing import config_hash
from vinebench.registry import methods, resolve_method
from vinebench.train.cells import distinct_training_sets, plan_for, trainable_method
from vinebench.train.trainer import model_key

KEYS = json.loads((Path(__file__).parent / "data" / "model_keys.json").read_text())


def _learned_specs() -> list[str]:
    specs = []
    for name in methods.names():
        entry = resolve_method(name).entry
        if entry.meta.learned and name != "precomputed":
            specs += [name, *(f"{name}+{v}" for v in sorted(entry.variants))]
    return specs


def test_every_learned_spec_is_pinned():
    assert sorted(_learned_specs()) == sorted(KEYS["configs"])


@pytest.mark.parametrize("spec", sorted(KEYS["configs"]))
def test_config_and_plan_hashes_are_the_pinned_ones(spec):
    assert config_hash(trainable_method(spec, "cpu").model_config()) == KEYS["configs"][spec]
    for recipe in ("paper", "cpu", "smoke"):
        assert plan_for(spec, recipe, "cpu").hash() == KEYS["plans"][f"{recipe} {spec}"], recipe


@pytest.mark.integration
def test_model_folders_on_the_tiny_twin_are_the_pinned_ones(tiny_twins_cache, monkeypatch):
    from vinebench.registry import protocol
    from vinebench.synth import default_store

    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    store = default_store("tempo-vine", "tiny", 0)
    data = distinct_training_sets(protocol("tempo_livox_zones"), store)[0].data
    got = {f"{recipe} {spec}": model_key(trainable_method(spec, "cpu"), data,
                                         plan_for(spec, recipe, "cpu")).folder
           for spec in ("minkunext_vine", "pointnetvlad") for recipe in ("smoke", "cpu")}
    assert got == KEYS["folders"]
