"""`vinebench bench evaluation [--protocol P]`: a protocol's whole evaluation against its bare
searches, and what the vineyard-aware scores add to it.

Each table row of the protocol gets a seeded random descriptor of `--dim` dimensions (the time
does not depend on their values). The row gives
- search_s: the exact top-k searches of every (database, query set) pair alone (`rank`),
- recalls_s: the evaluation without the vineyard-aware scores (ground truth, searches, Recall@N,
  Recall@1%, MRR, the splits' leakage) plus the 95 % bootstrap intervals of the report,
- evaluate_s: the same with the vineyard-aware scores (vinebench.eval.vineyard: the scans' row
  labels, read from their cache after a first untimed computation, top-1 outcomes, strata, loop
  closure, radius sweep), as `vinebench run` does it,
each at every Matryoshka size when `--nested` lists them; ratio = evaluate_s / search_s and
vineyard_ratio = evaluate_s / recalls_s. `--repeats N` gives the medians of N runs.
"""

from __future__ import annotations

import time

import numpy as np

from vinebench.bench.common import add_output_options, report
from vinebench.options import add_data_options


def register(sub) -> None:
    p = sub.add_parser("evaluation", help="time of a protocol's whole evaluation against its bare "
                                          "exact searches, with and without the vineyard-aware "
                                          "scores")
    p.add_argument("--protocol", default="tempo_livox_zones",
                   help="protocol name (default %(default)s)")
    add_data_options(p)
    p.add_argument("--dim", type=int, default=192, help="descriptor size (default %(default)s)")
    p.add_argument("--nested", default="",
                   help="Matryoshka sizes, comma-separated, ending at --dim (default: none)")
    p.add_argument("--similarity", choices=("euclidean", "cosine"), default="euclidean")
    p.add_argument("--repeats", type=int, default=1, help="runs to take the median of")
    add_output_options(p, "evaluation")
    p.set_defaults(func=main)


def measure(store, table, splits, dim: int, nested: tuple[int, ...], similarity: str,
            repeats: int = 1) -> dict:
    from vinebench.eval.evaluate import Descriptors, evaluate, needed_rows
    from vinebench.eval.metrics import needed_k
    from vinebench.eval.ranking import rank
    from vinebench.report.aggregate import estimate
    from vinebench.embedding import query_context

    rows = needed_rows(splits)
    vectors = np.random.default_rng(0).standard_normal((len(rows), dim), dtype=np.float32)
    descriptors = Descriptors(rows, vectors)
    dims = list(nested) or [dim]

    def ranker(db, q, k):
        return rank(db, q, similarity, k)

    def searches() -> None:
        for split in splits:
            for pair in split.pairs:
                db, q = descriptors.of(pair.database), descriptors.of(pair.queries)
                for d in dims:
                    ranker(db[:, :d], q[:, :d], needed_k(len(pair.database)))

    def evaluation(context) -> None:
        result = evaluate(table, splits, descriptors, ranker, dim, nested, quiet=True,
                          context=context, similarity=similarity)
        record = {"schema_version": 2, "splits": result.splits}
        estimate(record, ci=True)
        for d in nested[:-1]:
            estimate(record, prefix=str(d), ci=True)

    query_context(store, table)  # the row labels' first computation fills their cache
    times: dict[str, list[float]] = {"search_s": [], "recalls_s": [], "evaluate_s": []}
    for _ in range(repeats):
        for name, work in (("search_s", searches), ("recalls_s", lambda: evaluation(None)),
                           ("evaluate_s", lambda: evaluation(query_context(store, table)))):
            t0 = time.perf_counter()
            work()
            times[name].append(time.perf_counter() - t0)
    median = {name: float(np.median(t)) for name, t in times.items()}
    return {"pairs": sum(len(s.pairs) for s in splits),
            "queries": sum(len(p.queries) for s in splits for p in s.pairs), "dim": dim,
            "sizes": len(dims), **median,
            "ratio": median["evaluate_s"] / median["search_s"] if median["search_s"] > 0 else None,
            "vineyard_ratio": (median["evaluate_s"] / median["recalls_s"]
                               if median["recalls_s"] > 0 else None)}


def main(args) -> int:
    from vinebench.errors import VinebenchError
    from vinebench.registry import protocol as get_protocol
    from vinebench.runner import open_data
    from vinebench.synth.presets import preset

    if args.repeats < 1:
        raise VinebenchError(f"--repeats {args.repeats}: give at least 1")
    nested = tuple(int(d) for d in args.nested.split(",") if d.strip())
    if nested and (nested[-1] != args.dim or list(nested) != sorted(set(nested))):
        raise VinebenchError(f"--nested {args.nested!r} must rise to --dim {args.dim}")
    proto = get_protocol(args.protocol)
    store = open_data(args.data, proto.dataset, preset(args.preset), verify=False,
                      sensor=proto.sensor)
    table = proto.select(store.table)
    splits = proto.splits(table)
    row = {"protocol": args.protocol, **measure(store, table, splits, args.dim, nested,
                                                     args.similarity, args.repeats)}
    report(args, "evaluation", [row], {"fingerprint": store.fingerprint})
    return 0
