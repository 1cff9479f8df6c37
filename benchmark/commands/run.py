"""`vinebench run --method M --protocol P`: one cell of the benchmark."""

from __future__ import annotations

from pathlib import Path

from vinebench.arguments import seed_int
from vinebench.options import add_data_options, add_training_options, training_options


def register(sub) -> None:
    from vinebench.results import OVERWRITE_MODES

    p = sub.add_parser("run", help="run one method on one protocol and keep the result record")
    p.add_argument("--method", required=True, help="method name, or name+variant (see `vinebench list methods`)")
    p.add_argument("--protocol", required=True, help="protocol name (see `vinebench list protocols`)")
    add_data_options(p)
    p.add_argument("--out", type=Path, default=Path("runs"), help="results folder (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, help="seed of the run, and of the training of a learned "
                                            "method (default: 0, and the recipe's for training)")
    p.add_argument("--overwrite", choices=OVERWRITE_MODES, default="missing",
                   help="missing: reuse a complete record made from the same inputs (default); "
                        "always: recompute; never: keep any existing record")
    p.add_argument("--weights", type=Path, help="checkpoint of a learned method (without it, the "
                                                "model trained for the cell, trained first if none)")
    add_training_options(p)
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), help="where a learned method runs")
    p.add_argument("--descriptors", type=Path, help="with --method precomputed: one descriptor per "
                                                    "scan, computed elsewhere (.npy, .npz, .h5)")
    p.add_argument("--similarity", choices=("euclidean", "cosine"),
                   help="with --method precomputed: how the descriptors are compared")
    p.add_argument("--no-cache", action="store_true", help="embed everything anew, keep no descriptors")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=main)


def headline_rows(record: dict) -> list[dict]:
    """Recall@1/5/10/25, Recall@1% and MRR of the record and of each Matryoshka prefix."""
    def row(label: str, m: dict) -> dict:
        r = m["recall_at"]
        pick = (lambda n: r[n - 1]) if r else (lambda n: None)
        return {"descriptor": label, "R@1": pick(1), "R@5": pick(5), "R@10": pick(10),
                "R@25": pick(25), "R@1%": m["recall_at_1pct"], "MRR": m["mrr"]}

    rows = [row(f"{record['method']['dim']}-D", record)]
    rows += [row(f"{d}-D prefix", m) for d, m in record.get("prefixes", {}).items()
             if int(d) != record["method"]["dim"]]
    return rows


def main(args) -> int:
    import os

    from tabulate import tabulate

    from vinebench.runner import RunOptions, run
    from vinebench.synth.presets import preset

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see vinebench.commands.train
    outcome = run(RunOptions(method=args.method, protocol=args.protocol, data=args.data,
                             out=args.out, seed=args.seed or 0, **training_options(args), overwrite=args.overwrite,
                             quiet=args.quiet, cache=not args.no_cache, weights=args.weights,
                             device=args.device, preset=preset(args.preset),
                             descriptors=args.descriptors, similarity=args.similarity))
    rec = outcome.record
    if outcome.reused:
        print(f"record {outcome.path} is complete; nothing to do (--overwrite always recomputes it)")
    ds = rec["dataset"]
    print(f"{rec['method']['spec']} on {rec['protocol']['name']} | dataset {ds['name']}"
          f"{' (synthetic)' if ds['synthetic'] else ''} {ds['fingerprint'][:12]} | "
          f"{rec['queries_evaluated']} queries evaluated, {rec['queries_skipped']} without a true "
          f"match skipped, {rec['pairs']} pairs")
    print(tabulate(headline_rows(rec), headers="keys", floatfmt=".2f", missingval="-"))
    if rec.get("points_dropped_nonfinite"):
        print(f"{rec['points_dropped_nonfinite']} NaN or infinite points were dropped")
    print(f"record: {outcome.path}")
    return 0
