"""The splits every catalogue protocol makes of the tiny twins, pinned so none changes silently.

After an intended change to a protocol or to the twin, rewrite the pinned file with
`python tests/test_protocol_stats.py` and commit it with the change.

The twins are pinned by generator version and scan count, not by fingerprint: another processor
builds the same clouds but GNSS positions that differ in their last bits, so another fingerprint
(vinebench.regression.check); the splits do not depend on those bits.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

import pytest


PINNED = Path(__file__).parent / "data" / "protocol_stats_tiny.json"


def pair_sizes(pairs: list[dict]) -> dict[str, int]:
    """How many pairs have each (database size x query-set size)."""
    counts = Counter(f"{p['database']}x{p['queries']}" for p in pairs)
    return dict(sorted(counts.items()))


def protocol_stats(stores: dict) -> dict:
    from vinebench.protocols.catalogue import PROTOCOLS
    from vinebench.protocols.describe import describe

    out = {"twins": {name: {"version": store.meta["source"]["version"], "scans": len(store.table)}
                     for name, store in sorted(stores.items())},
           "protocols": {}}
    for protocol in PROTOCOLS:
        store = stores[protocol.dataset]
        doc = describe(protocol, protocol.select(store.table))
        out["protocols"][protocol.name] = [
            {"cell": c["label"], "train": c["train"], "database": c["database"], "queries": c["queries"],
             "pairs": len(c["pairs"]), "pair_sizes": pair_sizes(c["pairs"]),
             "leakage": None if c["leakage"] is None else round(c["leakage"], 6)}
            for c in doc["cells"]]
    return out


def tiny_twins(root: Path) -> dict:
    from vinebench.synth import generate

    return {dataset: generate(dataset, root / dataset, "tiny", 0, quiet=True) for dataset in ("tempo-vine", "blt")}


@pytest.mark.integration
def test_catalogue_splits_of_the_tiny_twins_are_pinned(tiny_twins_cache, monkeypatch):
    from vinebench.synth import default_store

    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    stats = protocol_stats({dataset: default_store(dataset, "tiny", 0) for dataset in ("tempo-vine", "blt")})
    pinned = json.loads(PINNED.read_text())
    assert stats["twins"] == pinned["twins"], "the tiny twins changed"
    assert set(stats["protocols"]) == set(pinned["protocols"]), "the catalogue changed"
    for name, cells in pinned["protocols"].items():
        assert stats["protocols"][name] == cells, f"protocol {name} splits the tiny twin differently"


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        PINNED.write_text(json.dumps(protocol_stats(tiny_twins(Path(tmp))), indent=1) + "\n")
    print(f"wrote {PINNED}", file=sys.stderr)
