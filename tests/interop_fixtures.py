"""A small store with hand-placed scans for the interop tests, and readers of the exported files
written from the formats the original repositories document."""

from __future__ import annotations

import pickle
import sys
import textwrap
from pathlib import Path

import numpy as np

from conftest import make_store

EAST = 405156.0      # inside the first TEMPO-VINE test zone's easting range
NORTH = 5025000.0    # 18.79 m south of that zone's lower edge: scans here are training scans
# Integer offsets (north of NORTH) keep every distance exact, so the boundaries can be tested:
# run1 holds A=0, C=7, E=15 (training) and 30, 40 (in the zone); run2 holds B=3, D=10, F=18
# (training) and 35, 45 (in the zone). From A: B is a positive (3 m), C exactly 7 m away is not,
# D (10 m) is a non-negative, E exactly 15 m away is a negative, and so is F.
RUNS = {("2024-02-15", "run1"): [0, 7, 15, 30, 40], ("2024-02-15", "run2"): [3, 10, 18, 35, 45]}


def interop_store(root: Path) -> Path:
    return make_store(root, {key: np.c_[np.full(len(north), EAST), NORTH + np.array(north, float)]
                             for key, north in RUNS.items()})


def scan_id(run: str, north: int) -> str:
    """The id conftest.scan_rows gives the scan of `run` at offset `north`."""
    return f"2024-02-15_{run}_livox_{RUNS[('2024-02-15', run)].index(north)}"


# ---- readers, from the repositories' documented formats -------------------------------------
def get_queries_dict(path: Path) -> dict:
    """PointNetVLAD loading_pointclouds.get_queries_dict:
    {key: {'query': file, 'positives': [keys], 'negatives': [keys]}}."""
    with open(path, "rb") as handle:
        return pickle.load(handle)


def get_sets_dict(path: Path) -> list:
    """PointNetVLAD loading_pointclouds.get_sets_dict:
    [{key: {'query': file, 'northing': value, 'easting': value, <set index>: [keys]}}, ...]."""
    with open(path, "rb") as handle:
        return pickle.load(handle)


def load_pc_file(base: Path, filename: str) -> np.ndarray:
    """PointNetVLAD loading_pointclouds.load_pc_file: 4,096 x 3 float64 values, or nothing."""
    pc = np.fromfile(base / filename, dtype=np.float64)
    if pc.shape[0] != 4096 * 3:
        return np.array([])
    return pc.reshape(pc.shape[0] // 3, 3)


def load_raw_bin(path: Path) -> np.ndarray:
    """The KITTI layout the raw clouds use: float32 x, y, z, intensity per point."""
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)


MINKLOC_BASE_DATASETS = textwrap.dedent('''
    import numpy as np

    class TrainingTuple:
        # MinkLoc3Dv2 datasets/base_datasets.py: an element for training; positives and
        # non_negatives sorted ndarrays of element ids, position (northing, easting)
        def __init__(self, id: int, timestamp: int, rel_scan_filepath: str, positives: np.ndarray,
                     non_negatives: np.ndarray, position: np.ndarray):
            assert position.shape == (2,)
            self.id = id
            self.timestamp = timestamp
            self.rel_scan_filepath = rel_scan_filepath
            self.positives = positives
            self.non_negatives = non_negatives
            self.position = position
''')


def load_minkloc_queries(path: Path, code_root: Path) -> tuple[dict, type]:
    """MinkLoc3Dv2 TrainingDataset: pickle.load of {id: TrainingTuple}, with the repository's
    `datasets.base_datasets` importable (here a stand-in written from its documented class)."""
    package = code_root / "datasets"
    package.mkdir(parents=True, exist_ok=True)
    (package / "__init__.py").write_text("")
    (package / "base_datasets.py").write_text(MINKLOC_BASE_DATASETS)
    saved = {k: sys.modules.pop(k) for k in ("datasets", "datasets.base_datasets") if k in sys.modules}
    sys.path.insert(0, str(code_root))
    try:
        from datasets.base_datasets import TrainingTuple

        with open(path, "rb") as handle:
            return pickle.load(handle), TrainingTuple
    finally:
        sys.path.remove(str(code_root))
        for k in ("datasets", "datasets.base_datasets"):
            sys.modules.pop(k, None)
        sys.modules.update(saved)


def in_sorted_array(e: int, array: np.ndarray) -> bool:
    """MinkLoc3Dv2 dataset_utils.in_sorted_array, by which its collate_fn builds the masks."""
    pos = np.searchsorted(array, e)
    return pos != len(array) and array[pos] == e
