"""Shared fixtures: an isolated cache folder and small hand-made dataset stores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vinebench.data.store_write import RunData, write_store
from vinebench.sites import TEMPO_ZONE_CENTRES


@pytest.hookimpl(tryfirst=True)  # before -m selects: the added markers count there
def pytest_collection_modifyitems(config, items):
    """A slow test is also an integration test, and runs only when the -m expression names
    `slow`: `pytest` and `pytest -m "not integration"` both leave it out."""
    slow = [item for item in items if item.get_closest_marker("slow")]
    for item in slow:
        item.add_marker(pytest.mark.integration)
    if "slow" not in (config.getoption("markexpr") or "") and slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if not item.get_closest_marker("slow")]


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path_factory, monkeypatch) -> Path:
    cache = tmp_path_factory.mktemp("cache")
    monkeypatch.setenv("VINEBENCH_CACHE", str(cache))
    return cache


@pytest.fixture(scope="session")
def tiny_twins_cache(tmp_path_factory) -> Path:
    """A cache folder holding the tiny twins of both datasets, built once a session; a test that
    reads them sets VINEBENCH_CACHE to it (vinebench.synth.default_store finds them there)."""
    from vinebench.synth import default_store

    cache = tmp_path_factory.mktemp("tiny-twins")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VINEBENCH_CACHE", str(cache))
        for dataset in ("tempo-vine", "blt"):
            default_store(dataset, "tiny", 0)
    return cache


@pytest.fixture(scope="module")
def torch_one_thread():
    """One torch thread: the results do not depend on it, and a busy second core cannot stall
    every parallel region of small problems."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def scan_rows(campaign: str, run: str, xy: np.ndarray, sensor: str = "livox") -> pd.DataFrame:
    return pd.DataFrame({
        "scan_id": [f"{campaign}_{run}_{sensor}_{i}" for i in range(len(xy))],
        "site": "aglie", "section": "trellis", "campaign": campaign, "date": campaign,
        "month": int(campaign[5:7]), "run": run, "sensor": sensor,
        "timestamp": np.arange(len(xy), dtype=float), "easting": xy[:, 0], "northing": xy[:, 1],
        "utm_zone": 32, "fix_status": 2,
    })


def cloud_at(xy: np.ndarray, seed: int, n: int = 200) -> np.ndarray:
    """A cloud that depends on the place only (plus a little per-scan noise)."""
    place = np.random.default_rng([int(round(xy[0])), int(round(xy[1]))])
    pts = place.uniform(-20, 20, (n, 3)).astype(np.float32)
    pts += np.random.default_rng(seed).normal(0, 0.01, pts.shape).astype(np.float32)
    return np.c_[pts, np.ones(n, np.float32)]


def make_store(root: Path, runs: dict[tuple[str, str], np.ndarray], clouds=None) -> Path:
    """A tempo-vine/livox store with one run per (campaign, run) key at the given positions."""
    data = []
    for j, ((campaign, run), xy) in enumerate(runs.items()):
        cl = clouds[(campaign, run)] if clouds else [cloud_at(p, 100 * j + i) for i, p in enumerate(xy)]
        data.append(RunData(scan_rows(campaign, run, xy), cl))
    write_store(root, "tempo-vine", data)
    return root


@pytest.fixture
def zone_store(tmp_path) -> Path:
    """Two runs of 30 scans along a line through the first TEMPO-VINE test zone, 2 m apart."""
    cx, cy = TEMPO_ZONE_CENTRES[0]
    line = np.c_[np.full(30, cx), cy - 29 + 2.0 * np.arange(30)]
    return make_store(tmp_path / "store", {("2024-02-15", "run1"): line,
                                           ("2024-02-15", "run2"): line + [0.5, 0.3]})


@pytest.fixture(scope="session")
def sample_report(tmp_path_factory) -> Path:
    """A whole report, with intervals, of hand-made records covering every part of it."""
    from report_records import sample_results
    from vinebench.report.build import build_report

    root = tmp_path_factory.mktemp("sample")
    build_report([sample_results(root / "results")], root / "reports", ci=True)
    return root / "reports"
