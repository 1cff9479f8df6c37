"""What a protocol makes of a scan table: counts per cell and pair, radii, zones, leakage."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vinebench.eval.groundtruth import leakage
from vinebench.protocols.base import Protocol, Split


def check_disjoint(split: Split) -> None:
    """The guarantees every split keeps; an AssertionError names the cell that breaks one."""
    train = set(split.train.tolist())
    for pair in split.pairs:
        queries = set(pair.queries.tolist())
        assert not queries & train, f"{split.label}/{pair.label}: a query is also a training scan"
        assert not queries & set(pair.database.tolist()), f"{split.label}/{pair.label}: a query is in the database"


def describe(protocol: Protocol, table: pd.DataFrame) -> dict:
    """Every cell of `protocol` on `table` (already `protocol.select`ed) as plain data."""
    cells = []
    for split in protocol.splits(table):
        queries = np.unique(np.concatenate([p.queries for p in split.pairs]))
        databases = np.unique(np.concatenate([p.database for p in split.pairs]))
        cells.append({
            "label": split.label,
            "train": int(len(split.train)),
            "database": int(len(databases)),
            "queries": int(len(queries)),
            "pairs": [{"label": p.label, "database": int(len(p.database)), "queries": int(len(p.queries))}
                      for p in split.pairs],
            "positive_radius": split.positive_radius,
            "tuple_radii": list(split.tuple_radii),
            "leakage": leakage(table, split),
        })
    doc = {"name": protocol.name, "kind": protocol.kind, "dataset": protocol.dataset,
           "sensor": protocol.sensor, "description": protocol.description,
           "config": protocol.config(), "scans": int(len(table)), "cells": cells}
    return doc


def describe_rows(doc: dict) -> list[dict]:
    """One table row per cell."""
    return [{"cell": c["label"], "train": c["train"], "pairs": len(c["pairs"]),
             "database": c["database"], "queries": c["queries"],
             "radius_m": c["positive_radius"], "tuple_radii_m": "/".join(f"{r:g}" for r in c["tuple_radii"]),
             "leakage_%": None if c["leakage"] is None else 100 * c["leakage"]} for c in doc["cells"]]
