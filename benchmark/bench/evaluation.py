"""`vinebench bench evaluation`: the time to score a protocol's retrievals, with and without the
vineyard-aware scores (vinebench.eval.vineyard), side by side on the same descriptors.

The descriptors are seeded random vectors, one per scan, so the ranking does the work a method's
descriptors give it and no method runs; the row labels are computed (or read from their cache)
before the timed runs and timed on their own.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vinebench.bench.common import add_output_options, report


def register(sub) -> None:
    p = sub.add_parser("evaluation", help="evaluation time of a protocol with and without the "
                                          "vineyard-aware scores (random descriptors)")
    p.add_argument("--protocol", default="tempo_livox_zones")
    p.add_argument("--data", type=Path, default=None, metavar="STORE",
                   help="a dataset store (default: the protocol dataset's twin of --preset)")
    p.add_argument("--preset", default="default", help="the twin's preset (default: %(default)s)")
    p.add_argument("--dim", type=int, default=256)
    p.add_argument("--repeats", type=int, default=1)
    add_output_options(p, "evaluation")
    p.set_defaults(func=main)


def main(args) -> int:
    from vinebench.data.rows import store_labels
    from vinebench.eval.evaluate import Descriptors, evaluate, needed_rows
    from vinebench.eval.ranking import rank
    from vinebench.registry import protocol as get_protocol
    from vinebench.runner import open_data, query_context
    from vinebench.synth.presets import preset

    proto = get_protocol(args.protocol)
    store = open_data(args.data, proto.dataset, preset(args.preset))
    table = proto.select(store.table)
    splits = proto.splits(table)
    rows = needed_rows(splits)
    rng = np.random.default_rng(0)
    desc = Descriptors(rows, rng.standard_normal((len(rows), args.dim), dtype=np.float32))
    ranker = lambda db, q, k: rank(db, q, "euclidean", k)
    t0 = time.perf_counter()
    store_labels(store)
    labels_s = time.perf_counter() - t0
    times: dict[str, list[float]] = {"recalls": [], "recalls+vineyard": []}
    for _ in range(args.repeats):
        for name in times:
            t0 = time.perf_counter()
            context = query_context(store, table) if name != "recalls" else None
            evaluate(table, splits, desc, ranker, args.dim, quiet=True, context=context)
            times[name].append(time.perf_counter() - t0)
    pairs = sum(len(s.pairs) for s in splits)
    queries = sum(len(p.queries) for s in splits for p in s.pairs)
    base = float(np.median(times["recalls"]))
    out = [{"scores": name, "protocol": proto.name, "scans": len(rows), "pairs": pairs,
            "queries": queries, "median_s": float(np.median(t)), "min_s": float(min(t)),
            "ratio": float(np.median(t)) / base} for name, t in times.items()]
    report(args, "evaluation", out, {"store": str(store.root), "fingerprint": store.fingerprint,
                                     "labels_s": labels_s})
    return 0
