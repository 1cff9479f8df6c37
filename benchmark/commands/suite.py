"""`vinebench suite list`, `vinebench suite run NAME [--shard K/N]` and `vinebench suite status NAME`."""

from __future__ import annotations

from pathlib import Path

from vinebench.errors import EXIT_FAILED, EXIT_OK
from vinebench.arguments import seed_int


def register(sub) -> None:
    from vinebench.options import add_data_options, add_training_options
    from vinebench.results import OVERWRITE_MODES

    parser = sub.add_parser("suite", help="run the grids that regenerate the paper's tables")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = actions.add_parser("list", help="the named suites")
    p.set_defaults(func=list_main)
    p = actions.add_parser("run", help="run every cell of a suite (complete cells are kept)")
    p.add_argument("name")
    add_data_options(p, many=True)
    p.add_argument("--out", type=Path, default=Path("runs"), help="results folder (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, help="seed of the runs, and of the trainings (default: 0, "
                                            "and the recipe's for training)")
    p.add_argument("--overwrite", choices=OVERWRITE_MODES, default="missing")
    add_training_options(p)
    p.add_argument("--shard", metavar="K/N", help="run only the K-th of N deterministic slices of "
                   "the cells (a model and the cells using it stay in one slice), so that N "
                   "processes together run the suite into one shared --out")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run_main)
    p = actions.add_parser("status", help="which cells of a suite are done, running or missing")
    p.add_argument("name")
    p.add_argument("--out", type=Path, default=Path("runs"), help="results folder (default: %(default)s)")
    p.set_defaults(func=status_main)


def list_main(args) -> int:
    from tabulate import tabulate

    from vinebench.protocols.suites import SUITES

    print(tabulate([{"name": s.name, "cells": len(s.cells()), "paper table": s.paper_table,
                     "description": s.description} for s in SUITES.values()], headers="keys"))
    return 0


def run_main(args) -> int:
    import os

    from tabulate import tabulate

    from vinebench.options import training_options

    from vinebench.shards import parse_shard
    from vinebench.suite import get_suite, run_suite
    from vinebench.synth.presets import preset

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see vinebench.commands.train
    get_suite(args.name)
    shard = parse_shard(args.shard) if args.shard is not None else None
    outcomes = run_suite(args.name, args.data, args.out, args.overwrite, args.quiet,
                         args.seed or 0, preset=preset(args.preset),
                         training=training_options(args), shard=shard)
    if shard is not None:
        print(f"shard {shard}: {len(outcomes)} of {len(get_suite(args.name).cells())} cells")
    rows = []
    for o in outcomes:
        rec = o.record or {}
        r = rec.get("recall_at")
        rows.append({"method": o.method, "protocol": o.protocol, "training": o.variant or "-",
                     "status": o.status,
                     "R@1": r[0] if r else None, "R@1%": rec.get("recall_at_1pct"),
                     "detail": o.detail or (str(o.path) if o.path else "")})
    print(tabulate(rows, headers="keys", floatfmt=".2f", missingval="-"))
    counts = {s: sum(o.status == s for o in outcomes) for s in ("done", "reused", "missing", "failed")}
    print(", ".join(f"{n} {s}" for s, n in counts.items()))
    return EXIT_FAILED if counts["failed"] else EXIT_OK


def status_main(args) -> int:
    from tabulate import tabulate

    from vinebench.suite import suite_status

    states = suite_status(args.name, args.out)
    rows = []
    for c in states:
        r = (c.record or {}).get("recall_at")
        rows.append({"method": c.method, "protocol": c.protocol, "training": c.variant or "-",
                     "state": c.state,
                     "R@1": r[0] if r else None, "record": c.detail or str(c.path)})
    print(tabulate(rows, headers="keys", floatfmt=".2f", missingval="-"))
    counts = {s: sum(c.state == s for c in states) for s in ("done", "running", "missing")}
    print(", ".join(f"{n} {s}" for s, n in counts.items()) + f" of {len(states)} records in {args.out}")
    return 0
