"""Hand-made result records with known numbers, built as the runner builds them."""

from __future__ import annotations

import json
from pathlib import Path

from vinebench import results
from vinebench.eval.evaluate import Evaluation
from vinebench.eval.metrics import MISS, from_first_hit, summarise
from vinebench.registry import protocol as get_protocol
from vinebench.record import Inputs, make_record

M = MISS  # a query whose true matches were not retrieved

PROVENANCE = {"vinebench": "0.1.0", "git": {"commit": "0" * 40, "dirty": False},
              "python": "3.11.7", "numpy": "2.4.6", "torch": "2.13.0", "open3d": "0.20.0",
              "platform": "Linux", "device": "cpu", "seed": 0, "date": "2026-01-02T03:04:05Z"}


def record(spec: str, protocol: str, splits: dict[str, list[tuple]], *, synthetic: bool = False,
           learned: bool | None = None, recipe: str | None = None, recipe_in: str = "method",
           fingerprint: str = "f" * 32, params: int | None = None, nested: tuple[int, ...] = ()
           ) -> dict:
    """A record of `spec` on `protocol`: `splits` maps each split label to its pairs, each
    (label, first_hit ranks, n_database) or (label, ranks, n_database, {prefix dims: ranks})."""
    name, _, variant = spec.partition("+")
    learned = name.startswith("mink") or name in ("pointnetvlad", "lpdnet") if learned is None else learned
    proto = get_protocol(protocol)
    split_docs, all_pairs = [], []
    per_dim: dict[int, list] = {d: [] for d in nested}
    for label, pairs in splits.items():
        own = []
        docs = []
        for label_p, ranks, n_db, *rest in pairs:
            metrics = from_first_hit(label_p, ranks, n_db, 0)
            doc = metrics.to_dict()
            if nested:
                prefix = rest[0]
                doc["prefix_first_hit"] = {str(d): list(prefix[d]) for d in nested}
                for d in nested:
                    per_dim[d].append(from_first_hit(label_p, prefix[d], n_db, 0))
            own.append(metrics)
            docs.append(doc)
        all_pairs += own
        split_docs.append({"label": label, "train": 10, "leakage": 0.0, "positive_radius": 5.0,
                           "tuple_radii": [7.0, 15.0], **vars(summarise(own)), "pairs": docs})
    prefixes = {}
    for d in nested:
        s = summarise(per_dim[d])
        prefixes[str(d)] = {"recall_at": s.recall_at, "recall_at_1pct": s.recall_at_1pct, "mrr": s.mrr}
    method = {"name": name, "variant": variant or None, "spec": spec, "family": name,
              "kind": "learned" if learned else "handcrafted", "dim": nested[-1] if nested else 32,
              "similarity": "euclidean", "params": params, "config": {"size": 32},
              "config_hash": "c" * 16, "weights_hash": "w" * 16 if learned else "none"}
    extra = {}
    if recipe is not None and recipe_in == "method":
        method["recipe"] = recipe
    elif recipe is not None:
        extra["training"] = {"recipe": recipe}
    inputs = Inputs(method=method,
                    protocol={"name": protocol, "kind": proto.kind, "hash": "p" * 16,
                              "config": proto.config()},
                    dataset={"name": proto.dataset, "fingerprint": fingerprint,
                             "synthetic": synthetic, "store": "/somewhere/store", "source": {}},
                    code_hash="x")
    rec = make_record(inputs, Evaluation(summarise(all_pairs), split_docs, prefixes), 0,
                      {"total_s": 1.0}, dict(PROVENANCE))
    return rec.to_json() | extra


def save(root: Path, rec: dict) -> Path:
    path = results.record_path(root, rec["dataset"]["name"], rec["protocol"]["name"],
                               rec["method"]["spec"])
    results.save(path, rec)
    return path


def save_schema1(root: Path, rec: dict) -> Path:
    """The record as vinebench wrote it before schema 2: every pair inline, no ranks."""
    old = json.loads(json.dumps(rec))
    old["schema_version"] = 1
    for split in old["splits"]:
        for pair in split["pairs"]:
            pair.pop("first_hit")
            pair.pop("prefix_first_hit", None)
    path = results.record_path(root, rec["dataset"]["name"], rec["protocol"]["name"],
                               rec["method"]["spec"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(old, indent=1))
    return path


def zone_sized_pairs(queries: int, seed: int = 0) -> list[tuple]:
    """The 2,550 pairs of a zone protocol on the default TEMPO-VINE twin, `queries` evaluated
    queries each, with first-hit ranks as a good method gives them (mostly 0, a few misses)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    pairs = []
    for i in range(2550):
        ranks = np.minimum(rng.geometric(0.6, queries) - 1, 30)
        ranks[ranks >= 25] = M
        pairs.append((f"aglie/trellis/2023-{i % 11:02d}-21/run{i % 3}/livox <- run{i}",
                      ranks.tolist(), 250))
    return pairs


def zone_record(spec: str = "scan_context", protocol: str = "tempo_livox_zones", **kw) -> dict:
    """Two pairs: R@1 (0 + 0 + 1 + miss -> 50 %) and (all first -> 100 %): the record's R@1 is 75 %.
    The databases hold 250 scans, so Recall@1% looks at the first 2: 75 % and 100 %, mean 87.5 %."""
    return record(spec, protocol, {protocol: [("run1 <- run2", [0, 0, 1, M], 250),
                                              ("run2 <- run1", [0, 0, 0, 0], 250)]}, **kw)


def latency_doc(path: Path) -> Path:
    """A `vinebench bench latency` output of two methods at three sizes."""
    rows = [{"method": m, "points": p, "voxels": p, "median_ms": ms * p / 4096, "min_ms": ms,
             "vs_first": 1.0, "device": "cpu", "input": "seed"}
            for m, ms in (("minkunext_vine", 40.0), ("minkunext", 90.0)) for p in (2048, 4096, 8192)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"benchmark": "latency", "date": "2026-01-02T03:04:05Z",
                                "machine": {}, "rows": rows}))
    return path


def sample_results(root: Path) -> Path:
    """Records for every part of the report: zone records of three methods on two datasets,
    seasonal matrices, a design choice, Matryoshka prefixes, and a latency run."""
    save(root, zone_record())
    save(root, zone_record("random", synthetic=True))
    save(root, zone_record("minkunext_vine", recipe="cpu"))
    save(root, zone_record("scan_context", "blt_zones"))
    save(root, zone_record("random", "blt_zones"))
    for protocol, labels in (("tempo_livox_months", ["february", "march", "may", "june_last", "september"]),
                             ("tempo_livox_packages", ["early", "mid", "late"])):
        cells = {f"{a}->{b}": [(f"{a}->{b}", [0, 0, 1, 4, M][: 2 + (i + j) % 4], 120)]
                 for i, a in enumerate(labels) for j, b in enumerate(labels)}
        save(root, record("minkunext_vine", protocol, cells, recipe="paper"))
    save(root, record("minkunext+design3", "tempo_livox_run2", {"february": [("f", [0, 2, 7, M], 300)]}))
    save(root, record("minkunext_vine+design9", "tempo_livox_run2", {"february": [("f", [0, 0, 1, 30], 3000)]}))
    months = {c: [(c, [0, 1, 2, M], 200, {64: [1, 2, M, M], 128: [0, 2, 3, M], 192: [0, 1, 2, M]})]
              for c in ("february", "may", "june_last")}
    save(root, record("minkunext_vine", "tempo_livox_run2_months", months, nested=(64, 128, 192)))
    latency_doc(root / "bench" / "latency.json")
    return root
