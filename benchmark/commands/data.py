"""`vinebench data ingest|info|synth|verify|realism|rows ...`: real data into a dataset store, what a
store holds, how realistic its scans are, and its passes and inter-rows.

Each subcommand is one `_add_<name>(subparsers)` function listed in SUBCOMMANDS; add another (such as
`data synth`) by writing its function and listing it there.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vinebench.errors import EXIT_FAILED, EXIT_OK
from vinebench.arguments import finite_float, seed_int


def register(sub) -> None:
    parser = sub.add_parser("data", help="ingest real data into a dataset store, or describe one",
                            description="Dataset stores: `data ingest` writes one from ROS bags or "
                                        "CSV exports, `data synth` a synthetic twin, `data info` "
                                        "describes one, `data verify` checks it and `data "
                                        "realism` measures what its scans see.")
    commands = parser.add_subparsers(dest="data_command", required=True, metavar="SUBCOMMAND")
    for add in SUBCOMMANDS:
        add(commands)


def _add_ingest(commands) -> None:
    from vinebench.data.sampling import DEFAULT_MAX_GAP
    from vinebench.sites import ALL_SENSORS, DATASETS

    p = commands.add_parser(
        "ingest", help="ingest ROS bags or CSV exports into a dataset store",
        description="Read ROS 1 bags (.bag), ROS 2 bags (MCAP or sqlite3) or the CSV export "
                    "layout, place each scan on the GNSS track, keep one scan every --step metres "
                    "and add the runs to the store at --out (a run already there is replaced).",
        epilog="Campaign, date, run and section come from the file and folder names (dates such "
               "as 2022-03-15, run1, trellis / vineyard / pergola); --mapping FILE (JSON or YAML, "
               '{"<glob>": {"campaign": ..., "date": ..., "run": ..., "section": ...}}) sets what '
               "the names do not say.")
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                   help="a bag, a ROS 2 bag folder, a CSV export folder, or a folder holding them")
    p.add_argument("--dataset", required=True, choices=DATASETS)
    p.add_argument("--sensor", required=True, choices=ALL_SENSORS)
    p.add_argument("--out", required=True, type=Path, metavar="STORE",
                   help="the dataset store folder (created if absent)")
    p.add_argument("--step", type=finite_float, default=None, metavar="M",
                   help="sampling distance in metres (default: 1 for tempo-vine, 0.5 for blt)")
    p.add_argument("--lidar-topic", default=None, metavar="T",
                   help="the lidar topic (default: found by message type)")
    p.add_argument("--gnss-topic", default=None, metavar="T",
                   help="the NavSatFix topic (default: found by message type)")
    p.add_argument("--keep-going", action="store_true",
                   help="skip inputs that cannot be read (listed in the summary) instead of "
                        "stopping at the first; the exit code is then 3 when any was skipped")
    p.add_argument("--mapping", type=Path, default=None, metavar="FILE",
                   help="JSON/YAML file of name -> campaign/date/month/run/section/site overrides")
    p.add_argument("--max-gap", type=finite_float, default=DEFAULT_MAX_GAP, metavar="S",
                   help="drop scans between two fixes more than S seconds apart "
                        "(default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_ingest)


def _add_info(commands) -> None:
    p = commands.add_parser("info", help="campaigns, runs, sensors, scan counts and extent of a store")
    p.add_argument("store", type=Path, metavar="STORE")
    p.add_argument("--json", action="store_true", help="print JSON (the total is `scans`)")
    p.set_defaults(func=run_info)


def _add_synth(commands) -> None:
    from vinebench.synth.cli import add_synth_parser

    add_synth_parser(commands)


def _add_verify(commands) -> None:
    p = commands.add_parser(
        "verify", help="check every file and scan of a store against its checksums",
        description="Check store.json, the index against the store's fingerprint, and every scan "
                    "file and scan against the sizes and checksums the index records; list every "
                    "damaged file. Exit code 0: intact; 1: damaged.")
    p.add_argument("store", type=Path, metavar="STORE")
    p.add_argument("--json", action="store_true", help="print JSON (`ok`, `damaged`, ...)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_verify)


def _add_store_or_twin(p, verb: str) -> None:
    """STORE, or --preset P [--dataset D] [--seed N] for the cached twins of a preset."""
    from vinebench.sites import DATASETS

    p.add_argument("store", nargs="?", type=Path, metavar="STORE", help="a dataset store folder")
    p.add_argument("--preset", default=None, metavar="P",
                   help=f"{verb} the cached synthetic twin of preset P instead of a STORE")
    p.add_argument("--dataset", choices=DATASETS, default=None,
                   help="with --preset: only this dataset's twin (default: both)")
    p.add_argument("--seed", type=seed_int, default=0, help="with --preset: the twin's seed "
                   "(default: %(default)s)")


def _add_realism(commands) -> None:
    p = commands.add_parser(
        "realism", help="realism statistics of a store or twin, per month and sensor",
        description="For the first campaign of each month: the share of returns beyond 10 m off "
                    "the row axis, Scan Context bin occupancy, range histograms and returns per "
                    "scan (from the scans, for any store); for a synthetic twin also the gap "
                    "fraction per height through one and three vine walls and the pergola roof's, "
                    "ray cast on the campaign's scene.",
        epilog="Give STORE, or --preset P for the cached twin of that preset (both datasets "
               "unless --dataset). Only scans heading along the rows are used where the row "
               "axis is known: a twin's own rows, or --row-bearing for a real store.")
    _add_store_or_twin(p, "measure")
    p.add_argument("--every", type=int, default=2, metavar="N",
                   help="measure every N-th selected scan of each run (default: %(default)s)")
    p.add_argument("--max-scans", type=int, default=None, metavar="N",
                   help="at most N scans per month, sensor and section, spread evenly")
    p.add_argument("--row-bearing", type=finite_float, default=None, metavar="DEG",
                   help="a real store's row axis, degrees clockwise from grid north: only scans "
                        "heading along it are used (default: every scan)")
    p.add_argument("--all-scans", action="store_true",
                   help="use every scan, also those not heading along the rows")
    p.add_argument("--scans-only", action="store_true",
                   help="skip the ray casting of a twin's scenes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print one JSON document (`stores`: one "
                                                       "entry per store)")
    p.set_defaults(func=run_realism)


def _add_rows(commands) -> None:
    p = commands.add_parser(
        "rows", help="passes, inter-rows and headland share per run, from the trajectory",
        description="Label every scan of a store from its runs' trajectories alone (straight "
                    "passes along the rows, headland turns, an inter-row id from the offset across "
                    "the rows; vinebench.data.rows) and print, per section, the row bearing and "
                    "inter-rows, and per run its passes, inter-rows and headland share. The labels "
                    "are cached by the store's fingerprint; the evaluation reads them.",
        epilog="Give STORE, or --preset P for the cached twins of that preset (both datasets "
               "unless --dataset); a twin's labels are also checked against its own layout.")
    _add_store_or_twin(p, "label")
    p.add_argument("--json", action="store_true", help="print one JSON document (`stores`: one "
                                                       "entry per store)")
    p.set_defaults(func=run_rows)


SUBCOMMANDS = [_add_ingest, _add_info, _add_synth, _add_verify, _add_realism, _add_rows]


def run_ingest(args: argparse.Namespace) -> int:
    from vinebench.data.ingest import ingest
    from vinebench.data.ingest_report import IngestFailed, summary_text

    try:
        report = ingest(args.paths, args.dataset, args.sensor, args.out, step=args.step,
                        lidar_topic=args.lidar_topic, gnss_topic=args.gnss_topic,
                        keep_going=args.keep_going, mapping=args.mapping, max_gap=args.max_gap,
                        quiet=args.quiet)
    except IngestFailed as exc:
        _print_report(exc.report, args.json, summary_text)
        raise
    _print_report(report, args.json, summary_text)
    if report.skipped:
        from vinebench.errors import EXIT_SKIPPED

        return EXIT_SKIPPED
    return 0


def _print_report(report, as_json: bool, summary_text) -> None:
    if as_json:
        print(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        print(summary_text(report))
    sys.stdout.flush()


def run_info(args: argparse.Namespace) -> int:
    from vinebench.data.info import info_text, store_info
    from vinebench.data.store import DatasetStore

    info = store_info(DatasetStore.open(args.store))
    print(json.dumps(info, indent=2, allow_nan=False) if args.json else info_text(info))
    return 0


def run_verify(args: argparse.Namespace) -> int:
    from vinebench.data.verify import verification_text, verify_store

    result = verify_store(args.store, quiet=args.quiet or args.json)
    print(json.dumps(result.to_dict(), indent=2, allow_nan=False) if args.json else verification_text(result))
    return EXIT_OK if result.ok else EXIT_FAILED


def _stores_of(args: argparse.Namespace, command: str) -> list:
    """The one STORE, or the twins of --preset (of --dataset, else both), that `command` reads."""
    from vinebench.errors import DataError

    if (args.store is None) == (args.preset is None):
        raise DataError(f"data {command} reads one STORE or the twins of one --preset: give "
                        "exactly one of them")
    if args.dataset is not None and args.preset is None:
        raise DataError("--dataset picks a twin of --preset; a STORE says its own dataset")
    if args.store is not None:
        from vinebench.data.store import DatasetStore

        return [DatasetStore.open(args.store)]
    from vinebench.sites import DATASETS
    from vinebench.synth import default_store

    return [default_store(d, args.preset, args.seed)
            for d in ([args.dataset] if args.dataset else DATASETS)]


def run_rows(args: argparse.Namespace) -> int:
    from vinebench.data.rows_cache import store_labels
    from vinebench.data.rows_report import summary, summary_text

    docs = []
    for store in _stores_of(args, "rows"):
        labels = store_labels(store)
        doc = {"store": str(store.root), "dataset": store.dataset,
               "fingerprint": store.fingerprint, **summary(store.table, labels)}
        if store.synthetic:
            from vinebench.synth.rowcheck import check

            seed = int((store.meta.get("source") or {}).get("seed", 0))
            doc["layout_check"] = check(store.table, labels, store.dataset, seed)
        docs.append(doc)
        if not args.json:
            check_line = ""
            if "layout_check" in doc:
                c = doc["layout_check"]
                check_line = (f"\nagainst the twin's layout: {c['in_row_correct_pct']} % of "
                              f"{c['in_row_scans']} in-row scans in their true inter-row, "
                              f"{c['headland_correct_pct']} % of {c['headland_scans']} headland "
                              "scans labelled headland")
            print(f"{store.dataset} store {store.root} ({store.fingerprint[:12]})\n"
                  + summary_text(doc) + check_line + "\n")
            sys.stdout.flush()
    if args.json:
        print(json.dumps({"stores": docs}, indent=2, allow_nan=False))
    return 0


def run_realism(args: argparse.Namespace) -> int:
    from vinebench.realism.report import realism_document, realism_text
    from vinebench.errors import DataError

    if args.every < 1 or (args.max_scans is not None and args.max_scans < 1):
        raise DataError("--every and --max-scans must be 1 or more")
    stores = _stores_of(args, "realism")
    docs = []
    for store in stores:
        doc = realism_document(store, every=args.every, max_scans=args.max_scans,
                               row_bearing=args.row_bearing, all_scans=args.all_scans,
                               scans_only=args.scans_only, quiet=args.quiet or args.json)
        docs.append(doc)
        if not args.json:
            print(realism_text(doc) + "\n")
            sys.stdout.flush()
    if args.json:
        print(json.dumps({"stores": docs}, indent=2, allow_nan=False))
    return 0
