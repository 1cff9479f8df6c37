"""One cell of the benchmark: a method on a protocol on a dataset, into one result record."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from vinebench import results
from vinebench.results import OVERWRITE_MODES
from vinebench.cache import DescriptorCache
from vinebench.data.clouds import clean_cloud
from vinebench.data.store import DatasetStore
from vinebench.errors import RecordError, VinebenchError
from vinebench.eval.groundtruth import true_matches
from vinebench.eval.metrics import PairMetrics, needed_k, pair_metrics, summarise
from vinebench.eval.ranking import rank
from vinebench.hashing import config_hash
from vinebench.progress import progress_bar
from vinebench.protocols.describe import leakage
from vinebench.provenance import provenance
from vinebench.registry import method_entry, parse_method_spec, protocol as get_protocol

Overwrite = Literal["never", "always", "missing"]
EMBED_BATCH = 32


@dataclass(frozen=True)
class RunOptions:
    method: str
    protocol: str
    data: Path | None = None
    out: Path = Path("runs")
    seed: int = 0
    overwrite: Overwrite = "missing"
    quiet: bool = False
    cache: bool = True
    weights: Path | None = None
    device: str | None = None
    preset: str = "default"


@dataclass(frozen=True)
class RunOutcome:
    path: Path
    record: dict
    reused: bool


def open_data(data: Path | None, dataset: str, preset: str = "default") -> DatasetStore:
    """The store at `data`, or else the synthetic twin of `dataset` at `preset` (built once into
    the cache folder; see vinebench.synth)."""
    if data is not None:
        return DatasetStore.open(data)
    from vinebench.synth import default_store

    return default_store(dataset, preset)


def run(opts: RunOptions) -> RunOutcome:
    if opts.overwrite not in OVERWRITE_MODES:
        raise VinebenchError(f"--overwrite {opts.overwrite!r}: use one of {', '.join(OVERWRITE_MODES)}")
    started = time.perf_counter()
    name, variant = parse_method_spec(opts.method)
    entry = method_entry(name)
    protocol = get_protocol(opts.protocol)
    overrides = _device_override(entry, opts.device)
    config = entry.config_for(variant, **overrides)
    store = open_data(opts.data, protocol.dataset, opts.preset)
    if store.dataset != protocol.dataset:
        raise VinebenchError(f"protocol {protocol.name!r} is for dataset {protocol.dataset!r}, but "
                             f"{store.root} holds {store.dataset!r}: pick a {store.dataset} protocol")
    path = results.record_path(opts.out, store.dataset, protocol.name, opts.method)
    existing = _existing(path, opts.overwrite)
    if existing is not None and opts.overwrite == "never":
        return RunOutcome(path, existing, reused=True)

    _seed_everything(opts.seed)
    method = entry.factory(config)
    if opts.weights is not None:
        if not hasattr(method, "load_weights"):
            raise VinebenchError(f"method {name!r} is {entry.meta.kind} and takes no --weights")
        method.load_weights(Path(opts.weights))
    weights_hash = getattr(method, "weights_hash", None) or "none"
    method_info = {
        "name": name, "variant": variant, "spec": opts.method, "family": entry.meta.family,
        "kind": entry.meta.kind, "dim": int(method.meta.dim), "similarity": method.meta.similarity,
        "params": entry.meta.params, "config": config, "config_hash": config_hash(config),
        "weights_hash": weights_hash,
    }
    protocol_info = {"name": protocol.name, "kind": protocol.kind, "hash": protocol.hash(),
                     "config": protocol.config()}
    dataset_info = {"name": store.dataset, "fingerprint": store.fingerprint,
                    "synthetic": store.synthetic, "store": str(store.root), "source": store.meta.get("source", {})}
    if existing is not None:
        diffs = results.same_inputs(existing, method_info, protocol_info, dataset_info)
        if not diffs:
            return RunOutcome(path, existing, reused=True)
        raise RecordError(f"record {path} was made from other inputs ({', '.join(diffs)} differ): "
                          "rerun with --overwrite always to replace it, or pick another --out")

    table = protocol.select(store.table)
    splits = protocol.splits(table)
    needed = np.unique(np.concatenate([np.r_[p.database, p.queries] for s in splits for p in s.pairs]))
    t0 = time.perf_counter()
    cache = DescriptorCache() if opts.cache else None
    try:
        descriptors, dropped, from_cache = embed_rows(method, store, table, needed, cache, opts.quiet,
                                                      (name, method_info["config_hash"], weights_hash))
    finally:
        if cache is not None:
            cache.close()
    embed_s = time.perf_counter() - t0
    position = np.full(len(table), -1, dtype=np.int64)
    position[needed] = np.arange(len(needed))

    t0 = time.perf_counter()
    xy = table[["easting", "northing"]].to_numpy(np.float64)
    n_pairs = sum(len(s.pairs) for s in splits)
    dims = list(method.meta.nested_dims) or [int(method.meta.dim)]
    per_dim: dict[int, list[PairMetrics]] = {d: [] for d in dims}
    split_docs = []
    with progress_bar(n_pairs, "evaluating", opts.quiet, unit="pair") as advance:
        for split in splits:
            split_pairs: list[PairMetrics] = []
            for pair in split.pairs:
                matches = true_matches(xy[pair.database], xy[pair.queries], split.positive_radius)
                k = needed_k(len(pair.database))
                db_desc = descriptors[position[pair.database]]
                q_desc = descriptors[position[pair.queries]]
                for d in dims:
                    ranked = _rank(method, db_desc[:, :d], q_desc[:, :d], k)
                    metrics = pair_metrics(pair.label, ranked, matches, len(pair.database))
                    per_dim[d].append(metrics)
                    if d == dims[-1]:
                        split_pairs.append(metrics)
                advance(1)
            summary = summarise(split_pairs)
            split_docs.append({"label": split.label, "train": int(len(split.train)),
                               "leakage": leakage(table, split),
                               "positive_radius": split.positive_radius,
                               "tuple_radii": list(split.tuple_radii), **vars(summary),
                               "pairs": [p.to_dict() for p in split_pairs]})
    eval_s = time.perf_counter() - t0
    full = summarise(per_dim[dims[-1]])
    prefixes = {}
    if method.meta.nested_dims:
        for d in dims:
            s = summarise(per_dim[d])
            prefixes[str(d)] = {"recall_at": s.recall_at, "recall_at_1pct": s.recall_at_1pct,
                                "mrr": s.mrr}
    record = {
        "schema_version": results.SCHEMA_VERSION,
        "method": method_info,
        "protocol": protocol_info,
        "dataset": dataset_info,
        "recall_at": full.recall_at,
        "recall_at_1pct": full.recall_at_1pct,
        "mrr": full.mrr,
        "queries_evaluated": full.queries_evaluated,
        "queries_skipped": full.queries_skipped,
        "pairs": full.pairs,
        "pairs_without_matches": full.pairs_without_matches,
        "points_dropped_nonfinite": int(dropped),
        "splits": split_docs,
        "prefixes": prefixes,
        "timings": {"embed_s": embed_s, "eval_s": eval_s, "total_s": time.perf_counter() - started,
                    "scans_embedded": int(len(needed) - from_cache), "scans_from_cache": int(from_cache)},
        "provenance": provenance(str(getattr(method, "device", "cpu")), opts.seed),
    }
    results.save(path, record)
    return RunOutcome(path, record, reused=False)


def embed_rows(method, store: DatasetStore, table, rows: np.ndarray, cache: DescriptorCache | None,
               quiet: bool, key: tuple[str, str, str]) -> tuple[np.ndarray, int, int]:
    """Descriptors of table rows `rows`, from the cache where possible: (descriptors, dropped, cached)."""
    dim = int(method.meta.dim)
    out = np.empty((len(rows), dim), dtype=np.float32)
    shas = table["sha"].to_numpy()[rows]
    ids = table["scan_id"].to_numpy()[rows]
    store_row = store_rows(store, ids)
    cached = cache.get(key, list(dict.fromkeys(shas)), dim) if cache is not None else {}
    dropped = 0
    todo = []
    for i, sha in enumerate(shas):
        if sha in cached:
            out[i], d = cached[sha]
            dropped += d
        else:
            todo.append(i)
    with progress_bar(len(rows), f"embedding ({method.meta.name})", quiet) as advance:
        advance(len(rows) - len(todo))
        for start in range(0, len(todo), EMBED_BATCH):
            batch = todo[start:start + EMBED_BATCH]
            clouds, counts = [], []
            for i in batch:
                cloud, d = clean_cloud(store.cloud(store_row[i]), f"scan {ids[i]} of {store.root}")
                clouds.append(cloud)
                counts.append(d)
            desc = np.asarray(method.embed(clouds), dtype=np.float32)
            if desc.shape != (len(batch), dim):
                raise VinebenchError(f"method {method.meta.name!r} returned descriptors of shape "
                                     f"{desc.shape} for {len(batch)} clouds; expected {(len(batch), dim)}")
            if not np.isfinite(desc).all():
                raise VinebenchError(f"method {method.meta.name!r} returned NaN or infinite descriptors")
            out[batch] = desc
            dropped += sum(counts)
            if cache is not None:
                cache.put(key, [(shas[i], desc[j], counts[j]) for j, i in enumerate(batch)])
            advance(len(batch))
    return out, dropped, len(rows) - len(todo)


def store_rows(store: DatasetStore, scan_ids: np.ndarray) -> np.ndarray:
    """Rows of the store's table holding the given scan ids."""
    where = {sid: i for i, sid in enumerate(store.table["scan_id"])}
    return np.array([where[sid] for sid in scan_ids], dtype=np.int64)


def _rank(method, database: np.ndarray, queries: np.ndarray, k: int) -> np.ndarray:
    custom = getattr(method, "rank", None)
    if callable(custom):
        return custom(database, queries, k)
    return rank(database, queries, method.meta.similarity, k)


def _existing(path: Path, overwrite: str) -> dict | None:
    if overwrite == "always" or not path.exists():
        return None
    if overwrite == "never":
        try:
            return results.load(path)
        except RecordError:
            raise RecordError(f"record {path} exists but is unreadable, and --overwrite never keeps "
                              "it: delete it or rerun with --overwrite always") from None
    return results.load(path)


def _device_override(entry, device: str | None) -> dict:
    if device is None:
        return {}
    if device not in ("auto", "cpu", "cuda"):
        raise VinebenchError(f"--device {device!r}: use auto, cpu or cuda")
    if "device" in entry.defaults:
        return {"device": device}
    if device == "cuda":
        raise VinebenchError(f"method {entry.meta.name!r} runs on the CPU only; leave out --device cuda")
    return {}


def _seed_everything(seed: int) -> None:
    np.random.seed(seed % (2**32))
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)
