"""Training tuples of a cell's training scans, from their positions and the protocol's radii.

A scan's positives are the other training scans strictly closer than the positive radius
(easting / northing); its non-negatives those strictly closer than the non-negative radius, itself
included, as MinkLoc3Dv2 keeps them; its negatives all the others. Indices are positions in the
cell's list of training scans.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.train.tuples import neighbours


@dataclass(frozen=True)
class TrainingTuples:
    positives: list[np.ndarray]      # per scan: sorted int64 indices, the scan itself excluded
    non_negatives: list[np.ndarray]  # per scan: sorted int64 indices, the scan itself included

    def __len__(self) -> int:
        return len(self.positives)

    def negatives(self, i: int) -> np.ndarray:
        """Sorted indices of the scans that are not non-negatives of scan i."""
        keep = np.ones(len(self), dtype=bool)
        keep[self.non_negatives[i]] = False
        return np.flatnonzero(keep)


def training_tuples(xy: np.ndarray, radii: tuple[float, float]) -> TrainingTuples:
    """Tuples of the scans at positions `xy` (easting, northing) for (positive, non-negative) radii."""
    positive, non_negative = radii
    if not 0 < positive <= non_negative:
        raise ValueError(f"tuple radii {radii}: need 0 < positive <= non-negative")
    return TrainingTuples(list(neighbours(xy, positive, include_self=False)),
                          list(neighbours(xy, non_negative, include_self=True)))
