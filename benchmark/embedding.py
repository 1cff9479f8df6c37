"""The descriptors a run evaluates: each split's scans embedded (through the descriptor cache),
or looked up by scan id, and what the evaluation reads besides (the ranker, the query context)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.cache import DescriptorCache
from vinebench.data.clouds import clean_cloud
from vinebench.data.store import DatasetStore
from vinebench.data.verified import check_unchanged
from vinebench.errors import VinebenchError
from vinebench.eval.evaluate import Descriptors, Ranker, needed_rows
from vinebench.eval.ranking import rank
from vinebench.methods.base import DescriptorsByScan, Method, Reranking
from vinebench.progress import progress_bar
from vinebench.record import Inputs, Trained

EMBED_BATCH = 32


@dataclass(frozen=True)
class Embedded:
    per_split: list[Descriptors]  # the descriptors each split is evaluated with
    embedded: int
    dropped: int
    from_cache: int
    from_file: int = 0  # looked up by scan id (DescriptorsByScan), none embedded

    def counts(self) -> dict:
        if self.from_file:
            return {"scans_embedded": 0, "scans_from_cache": 0, "scans_from_file": self.from_file}
        return {"scans_embedded": self.embedded, "scans_from_cache": self.from_cache}


def embed_splits(method: Method, store: DatasetStore, table, splits, trained: Trained | None,
                 inputs: Inputs, use_cache: bool = True, quiet: bool = False) -> Embedded:
    """Descriptors of the table rows each split's pairs use, through the descriptor cache unless
    the run turns it off: with the method as it is, or with each split's trained model loaded in
    turn; a method holding its descriptors by scan id gives them itself."""
    if isinstance(method, DescriptorsByScan):
        rows = needed_rows(splits)
        vectors = method.descriptors_of(table["scan_id"].to_numpy()[rows].tolist())
        return Embedded([Descriptors(rows, vectors)] * len(splits), 0, 0, 0, from_file=len(rows))
    groups = ([(tuple(range(len(splits))), None)] if trained is None else
              [(m.splits, m.model.weights) for m in trained.models])
    per_split: list[Descriptors | None] = [None] * len(splits)
    embedded = dropped = from_cache = 0
    if use_cache and store.verify:  # cached descriptors skip the checksums of reading a scan
        check_unchanged(store)
    cache = DescriptorCache() if use_cache else None
    try:
        for members, weights in groups:
            if weights is not None:
                method.load_weights(weights)
            rows = needed_rows([splits[i] for i in members])
            vectors, d, c = embed_rows(method, store, table, rows, cache, quiet,
                                       inputs.cache_key(getattr(method, "weights_hash", None)))
            for i in members:
                per_split[i] = Descriptors(rows, vectors)
            embedded, dropped, from_cache = embedded + len(rows) - c, dropped + d, from_cache + c
    finally:
        if cache is not None:
            cache.close()
    return Embedded(per_split, embedded, dropped, from_cache)


def ranker(method: Method) -> Ranker:
    if isinstance(method, Reranking):
        return method.rank
    return lambda database, queries, k: rank(database, queries, method.meta.similarity, k)


def query_context(store: DatasetStore, table):
    """What the vineyard-aware scores read of the protocol's scans: positions, the trajectory's
    row labels (vinebench.data.rows), campaigns and months."""
    from vinebench.data.rows_cache import store_labels
    from vinebench.eval.outcomes import QueryContext

    labels = store_labels(store).for_table(table)
    return QueryContext(table[["easting", "northing"]].to_numpy(np.float64), labels,
                        table["campaign"].astype(str).to_numpy(), table["month"].to_numpy(np.int64))


def embed_rows(method, store: DatasetStore, table, rows: np.ndarray, cache: DescriptorCache | None,
               quiet: bool, key: tuple[str, str, str, str]) -> tuple[np.ndarray, int, int]:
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
