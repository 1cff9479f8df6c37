"""Synthetic twins of TEMPO-VINE and BLT: simulated campaigns written as ROS bags in the real
layout, then ingested by the real ingest into a dataset store (the embedded default data set).

    from vinebench.synth import default_store
    store = default_store("tempo-vine", preset="default", seed=0)

Modules: layout (the sites' terrain, rows and landmarks), structures and vegetation (their
meshes: what persists and what grows), scene (one campaign's meshes), phenology (what grows
when), sensors (VLP-16, MID360, OS1-16), trajectory (paths and poses), campaigns (runs and bag
names), gnss (NavSatFix), recorder (bags), presets, build (generate, cache). Heavy imports (open3d, rosbags) happen on first use.
"""

from __future__ import annotations

from vinebench.synth.presets import PRESETS, Preset, preset

__all__ = ["PRESETS", "Preset", "preset", "default_store", "generate", "GENERATOR_VERSION"]


def __getattr__(name: str):
    if name in ("default_store", "generate", "GENERATOR_VERSION", "cache_key"):
        import importlib

        return getattr(importlib.import_module("vinebench.synth.build"), name)
    raise AttributeError(name)
