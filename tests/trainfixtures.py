"""A small store to train on: two TEMPO-VINE Livox runs along a line through the first test zone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conftest import make_store
from vinebench.protocols.catalogue import TEMPO_ZONE_CENTRES

# Fast training settings for the small store: an epoch is a batch of 32 (two chunks of 16) and
# one of 16 (one chunk), of clouds of ~200 voxels.
FAST = ["--recipe", "smoke", "--batch-size", "32"]


def line_store(root: Path, n: int = 40, shift: float = 0.0) -> Path:
    """Scans every 2 m from 70 m south of the zone's centre to 8 m north of it: the northern
    ~15 of each run lie in the test zone (queries), the rest train."""
    cx, cy = TEMPO_ZONE_CENTRES[0]
    line = np.c_[np.full(n, cx + shift), cy - 70 + 2.0 * np.arange(n)]
    return make_store(root, {("2024-02-15", "run1"): line,
                             ("2024-03-15", "run1"): line + [0.7, 0.4]})
