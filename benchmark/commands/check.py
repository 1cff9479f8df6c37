"""`vinebench check [--update] [--quiet]`: the regression grid and the invariants of the records."""

from __future__ import annotations

from pathlib import Path

from vinebench.errors import EXIT_FAILED, EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("check", help="the regression grid on the tiny twins against its baselines, "
                                     "and the invariants of every record under results/")
    p.add_argument("--update", action="store_true",
                   help="rewrite the baselines of the cells that changed (nothing else)")
    p.add_argument("--results", type=Path, default=Path("results"),
                   help="the records whose invariants are checked (default: %(default)s); the "
                        "baselines are its regression/ folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no table of cells")
    p.set_defaults(func=main)


def main(args) -> int:
    import os
    import sys

    from tabulate import tabulate

    from vinebench.regression.check import run_check

    from vinebench.errors import VinebenchError

    if args.results.exists() and not args.results.is_dir() or not (args.results.exists()
                                                                   or args.update):
        what = "is not a folder" if args.results.exists() else "does not exist"
        raise VinebenchError(f"--results {args.results} {what}: pass the folder of result records "
                             "(default: results)")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see vinebench.commands.train
    res = run_check(args.results, update=args.update, quiet=args.quiet)
    if res.cells and not args.quiet:
        rows = [{"cell": name, "R@1 baseline": old["recall_at"][0] if old and old["recall_at"] else None,
                 "R@1": new["recall_at"][0] if new["recall_at"] else None,
                 "queries": new["queries_evaluated"], "seconds": seconds}
                for name, (old, new, seconds) in res.cells.items()]
        print(tabulate(rows, headers="keys", floatfmt=".2f", missingval="-"))
    for line in res.notes:
        print(f"vinebench check: note: {line}")
    for line in res.other_twin + res.unmatched:
        print(f"vinebench check: {line}", file=sys.stderr)
    if res.moved:
        print(f"vinebench check: {len({m.cell for m in res.moved})} cells moved from their "
              "baselines (nothing was rewritten; `vinebench check --update` rewrites them if the "
              "change is meant):", file=sys.stderr)
        print(tabulate([{"cell": m.cell, "metric": m.metric, "baseline": m.old, "now": m.new,
                         "difference": m.difference, "tolerance": m.tolerance} for m in res.moved],
                       headers="keys", floatfmt="+.2f", missingval="-"), file=sys.stderr)
    for problem in res.problems:
        print(f"vinebench check: {problem}", file=sys.stderr)
    for path in res.written:
        print(f"wrote {path}")
    for path in res.removed:
        print(f"removed {path} (no longer a cell of the grid)")
    verdict = "ok" if res.ok else "FAILED"
    print(f"vinebench check: {verdict}: {len(res.cells)} cells run, {len(res.moved)} moved metrics, "
          f"{len(res.problems)} problems in {res.records_checked} files under {args.results} "
          f"({res.seconds:.0f} s)")
    return EXIT_OK if res.ok else EXIT_FAILED
