"""`vinebench bench retrieval`: exact top-k search time of the evaluation's ranking."""

from __future__ import annotations

import time

import numpy as np

from vinebench.bench.common import add_output_options, report


def register(sub) -> None:
    p = sub.add_parser("retrieval", help="exact search of random descriptors (default 10,000 in 10,000 x 256)")
    p.add_argument("--queries", type=int, default=10_000)
    p.add_argument("--database", type=int, default=10_000)
    p.add_argument("--dim", type=int, default=256)
    p.add_argument("--k", type=int, default=25)
    p.add_argument("--repeats", type=int, default=3)
    add_output_options(p, "retrieval")
    p.set_defaults(func=main)


def main(args) -> int:
    from vinebench.eval.ranking import rank

    rng = np.random.default_rng(0)
    db = rng.standard_normal((args.database, args.dim), dtype=np.float32)
    q = rng.standard_normal((args.queries, args.dim), dtype=np.float32)
    rows = []
    for similarity in ("euclidean", "cosine"):
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            rank(db, q, similarity, args.k)
            times.append(time.perf_counter() - t0)
        rows.append({"similarity": similarity, "queries": args.queries, "database": args.database,
                     "dim": args.dim, "k": args.k, "median_s": float(np.median(times)),
                     "min_s": float(min(times)), "queries_per_s": args.queries / float(np.median(times))})
    report(args, "retrieval", rows)
    return 0
