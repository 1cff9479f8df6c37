"""`vinebench data synth --dataset tempo-vine|blt --preset P [--seed N] --out DIR`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from vinebench.arguments import seed_int


def add_synth_parser(commands) -> None:
    from vinebench.sites import DATASETS
    from vinebench.synth.presets import PRESETS

    presets = "; ".join(f"{p.name}: {p.description}" for p in PRESETS.values())
    p = commands.add_parser(
        "synth", help="simulate a synthetic twin of TEMPO-VINE or BLT: ROS bags plus their store",
        description="Simulate the campaigns of a dataset twin, write them as ROS bags in the real "
                    "topic layout under DIR/bags, and ingest them with `data ingest` into the "
                    "store DIR/store (marked synthetic). DIR is written all or nothing.",
        epilog=f"Presets: {presets}.")
    p.add_argument("--dataset", required=True, choices=DATASETS)
    p.add_argument("--preset", default="default", choices=list(PRESETS),
                   help="how much to simulate (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, default=0, help="world and noise seed (default: %(default)s)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="a new folder for bags/ and store/")
    p.add_argument("--workers", type=int, default=None,
                   help="simulation processes (default: the CPU count)")
    p.add_argument("--no-bags", action="store_true", help="delete the bags once ingested")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run_synth)


def run_synth(args: argparse.Namespace) -> int:
    from vinebench.synth.build import generate
    from vinebench.synth.presets import preset

    store = generate(args.dataset, args.out, preset(args.preset), args.seed, workers=args.workers,
                     quiet=args.quiet, keep_bags=not args.no_bags)
    src = {k: v for k, v in store.meta.get("source", {}).items() if k != "ingest"}
    table = store.table
    summary = {"out": str(args.out), "store": str(store.root), "dataset": store.dataset,
               "fingerprint": store.fingerprint, "scans": int(len(table)),
               "campaigns": int(table["campaign"].nunique()),
               "runs": int(table.groupby(["section", "campaign", "run", "sensor"]).ngroups),
               "scans_per_sensor": {k: int(v) for k, v in table.groupby("sensor").size().items()},
               "source": src}
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
        return 0
    print(f"synthetic {store.dataset} twin ({args.preset}, seed {args.seed}): {summary['scans']} "
          f"scans in {summary['runs']} runs of {summary['campaigns']} campaigns "
          f"({', '.join(f'{k} {v}' for k, v in summary['scans_per_sensor'].items())}); "
          f"fingerprint {store.fingerprint[:12]}")
    print(f"built in {src.get('seconds')} s (of which {src.get('ingest_s')} s ingesting, while "
          "other campaigns were simulated)")
    if not args.no_bags:
        print(f"bags: {Path(args.out) / 'bags'}")
    print(f"store: {store.root}  (use it with --data {store.root})")
    return 0
