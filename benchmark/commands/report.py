"""`vinebench report`: the paper's tables and figures and the leaderboard, from result records."""

from __future__ import annotations

import sys
from pathlib import Path


def register(sub) -> None:
    from vinebench.report import FORMATS, PARTS

    p = sub.add_parser("report", help="tables, figures and the leaderboard from result records")
    p.add_argument("--results", type=Path, action="append", default=None, metavar="DIR",
                   help="a folder of result records, once per folder (default: results/ and runs/)")
    p.add_argument("--out", type=Path, default=Path("reports"),
                   help="folder the report is written to (default: %(default)s)")
    p.add_argument("--only", nargs="+", action="extend", metavar="NAME",
                   help=f"write only these parts: {', '.join(PARTS)}")
    p.add_argument("--ci", action="store_true",
                   help="95%% bootstrap intervals of Recall@1 and Recall@1%% over queries")
    p.add_argument("--format", default=",".join(FORMATS),
                   help="comma-separated formats to write (default: %(default)s)")
    p.set_defaults(func=main)


def main(args) -> int:
    from vinebench.errors import VinebenchError
    from vinebench.report.build import build_report, parse_formats

    for folder in args.results or []:
        if not folder.is_dir():
            raise VinebenchError(f"--results {folder} is not a folder: pass a folder of result records")
    folders = args.results or [Path("results"), Path("runs")]
    report = build_report(folders, args.out, args.only, args.ci, parse_formats(args.format))
    for skipped in report.inputs.skipped:
        print(f"vinebench: warning: skipped {skipped.source}: {skipped.reason}", file=sys.stderr)
    found = ", ".join(str(f) for f in folders)
    print(f"{len(report.inputs.entries)} records and {len(report.inputs.latency)} latency runs "
          f"from {found}; {len(report.inputs.skipped)} files skipped")
    print(f"wrote {len(report.written)} files to {args.out}"
          + (f", removed {len(report.removed)} left from an earlier report" if report.removed else ""))
    return 0
