"""`precomputed`: descriptors computed outside vinebench, scored by vinebench's evaluation.

`vinebench run --method precomputed --descriptors FILE --similarity euclidean|cosine --protocol P`
reads one descriptor per scan from FILE (the layouts of vinebench.methods.descriptor_files) and ranks
them by the given similarity, so that a number from another pipeline is scored by the same code
as every other. The run reads no cloud; its record names the file and its SHA-256
(`method.descriptors`), and the SHA-256 is part of the config, so a record is reused only for the
very same file.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from vinebench.errors import DataError, VinebenchError
from vinebench.methods.base import SIMILARITIES, MethodEntry, MethodMeta, Progress

META = MethodMeta(
    name="precomputed", family="external", learned=False, dim=0, similarity="euclidean",
    external=True,
    description="Descriptors computed elsewhere, read from --descriptors FILE (.npy, .npz, .h5) "
                "and compared by --similarity",
)
DEFAULTS: dict[str, Any] = {"descriptors": None, "similarity": None, "sha256": None}


class PrecomputedDescriptors:
    """The descriptors of one file; `meta.dim` is the file's, `meta.similarity` the config's."""

    def __init__(self, config: dict[str, Any]):
        from vinebench.methods.descriptor_files import read_descriptor_file

        self.config = dict(config)
        if config.get("descriptors") is None:
            raise VinebenchError("method 'precomputed' needs --descriptors FILE (.npy, .npz or .h5)")
        if config.get("similarity") not in SIMILARITIES:
            raise VinebenchError(f"method 'precomputed' needs --similarity {' or '.join(SIMILARITIES)}: "
                                 "how its descriptors are compared")
        self.file = read_descriptor_file(config["descriptors"])
        if config.get("sha256") not in (None, self.file.sha256):
            raise DataError(f"descriptors {self.file.path} changed while the run started: rerun "
                            "once the file is written")
        self.meta = replace(META, dim=self.file.dim, similarity=config["similarity"])
        self.source = self.file.source()

    def descriptors_of(self, scan_ids: Sequence[str]) -> np.ndarray:
        return self.file.for_scans(scan_ids)

    def embed(self, clouds: Sequence[np.ndarray], progress: Progress | None = None) -> np.ndarray:
        raise VinebenchError("method 'precomputed' looks its descriptors up by scan id in "
                             "--descriptors; it computes none from clouds")


ENTRY = MethodEntry(meta=META, factory=PrecomputedDescriptors, defaults=DEFAULTS)
