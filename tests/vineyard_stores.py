"""Hand-built stores of a small vineyard: serpentine runs over two inter-rows 2 m apart in the
first TEMPO-VINE test zone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conftest import make_store
from vinebench.sites import TEMPO_ZONE_CENTRES

CX, CY = TEMPO_ZONE_CENTRES[0]
LENGTH = 40


def serpentine(first_x: float, second_x: float, north_first: bool = True) -> np.ndarray:
    """A run: up (or, not `north_first`, down) the inter-row at first_x, a U turn on the
    headland, back along second_x; a scan every metre."""
    ys = np.arange(LENGTH + 1.0)
    if not north_first:
        ys = ys[::-1]
    end = 1.0 if north_first else -1.0   # beyond the row end, on the side the first leg ends
    edge = LENGTH if north_first else 0.0
    turn = np.array([[first_x, edge + end], [first_x + 0.3 * (second_x - first_x), edge + 2 * end],
                     [first_x + 0.7 * (second_x - first_x), edge + 2 * end],
                     [second_x, edge + end]])
    path = np.r_[np.c_[np.full(len(ys), first_x), ys], turn,
                 np.c_[np.full(len(ys), second_x), ys[::-1]]]
    return path + [CX, CY]


def three_runs(root: Path) -> Path:
    """Three runs over two inter-rows 2 m apart: A (February) and C (June) drive x=0 north then
    x=2 south, B (May) drives x=0 south then x=2 north (each inter-row the other way from A)."""
    runs = {("2024-02-15", "run1"): serpentine(0.0, 2.0),
            ("2024-05-15", "run1"): serpentine(0.0, 2.0, north_first=False),
            ("2024-06-15", "run1"): serpentine(0.0, 2.0) + [0.1, 0.0]}
    return make_store(root, runs)
