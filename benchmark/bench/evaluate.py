"""`vinebench bench evaluate --protocol P`: a protocol's whole evaluation against its bare searches.

Each table row of the protocol gets a seeded random descriptor of `--dim` dimensions (the time
does not depend on their values). The row gives
- search_s: the exact top-k searches of every (database, query set) pair alone (`rank`),
- evaluate_s: the whole evaluation as `vinebench run` does it (the scans' row labels, ground
  truth, searches, every metric with the vineyard-aware scores, the splits' leakage) plus the
  95 % bootstrap intervals of the report, at each Matryoshka size when `--nested` lists them,
- ratio = evaluate_s / search_s.
"""

from __future__ import annotations

import time

import numpy as np

from vinebench.bench.common import add_output_options, report
from vinebench.commands.run import add_data_options


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="time of a protocol's whole evaluation against its bare "
                                        "exact searches")
    p.add_argument("--protocol", required=True, help="protocol name")
    add_data_options(p)
    p.add_argument("--dim", type=int, default=192, help="descriptor size (default %(default)s)")
    p.add_argument("--nested", default="",
                   help="Matryoshka sizes, comma-separated, ending at --dim (default: none)")
    p.add_argument("--similarity", choices=("euclidean", "cosine"), default="euclidean")
    add_output_options(p, "evaluate")
    p.set_defaults(func=main)


def measure(store, table, splits, dim: int, nested: tuple[int, ...], similarity: str) -> dict:
    from vinebench.eval.evaluate import Descriptors, evaluate, needed_rows
    from vinebench.eval.metrics import needed_k
    from vinebench.eval.ranking import rank
    from vinebench.report.aggregate import estimate
    from vinebench.runner import query_context

    rows = needed_rows(splits)
    vectors = np.random.default_rng(0).standard_normal((len(rows), dim), dtype=np.float32)
    descriptors = Descriptors(rows, vectors)
    dims = list(nested) or [dim]

    def ranker(db, q, k):
        return rank(db, q, similarity, k)

    t0 = time.perf_counter()
    queries = 0
    for split in splits:
        for pair in split.pairs:
            db, q = descriptors.of(pair.database), descriptors.of(pair.queries)
            for d in dims:
                ranker(db[:, :d], q[:, :d], needed_k(len(pair.database)))
            queries += len(pair.queries)
    search_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    evaluation = evaluate(table, splits, descriptors, ranker, dim, nested, quiet=True,
                          context=query_context(store, table), similarity=similarity)
    record = {"schema_version": 2, "splits": evaluation.splits}
    estimate(record, ci=True)
    for d in nested[:-1]:
        estimate(record, prefix=str(d), ci=True)
    evaluate_s = time.perf_counter() - t0
    return {"pairs": sum(len(s.pairs) for s in splits), "queries": queries, "dim": dim,
            "sizes": len(dims), "search_s": search_s, "evaluate_s": evaluate_s,
            "ratio": evaluate_s / search_s if search_s > 0 else None}


def main(args) -> int:
    from vinebench.errors import VinebenchError
    from vinebench.registry import protocol as get_protocol
    from vinebench.runner import open_data
    from vinebench.synth.presets import preset

    nested = tuple(int(d) for d in args.nested.split(",") if d.strip())
    if nested and (nested[-1] != args.dim or list(nested) != sorted(set(nested))):
        raise VinebenchError(f"--nested {args.nested!r} must rise to --dim {args.dim}")
    proto = get_protocol(args.protocol)
    store = open_data(args.data, proto.dataset, preset(args.preset), verify=False)
    table = proto.select(store.table)
    splits = proto.splits(table)
    row = {"protocol": args.protocol, **measure(store, table, splits, args.dim, nested,
                                                     args.similarity)}
    report(args, "evaluate", [row], {"store": str(store.root)})
    return 0
