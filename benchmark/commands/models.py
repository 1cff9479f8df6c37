"""`vinebench models list [--models DIR] [--json]`: the trained models of a model store."""

from __future__ import annotations

import json
from pathlib import Path


def register(sub) -> None:
    parser = sub.add_parser("models", help="the trained models of a model store")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = actions.add_parser("list", help="every model folder with what it was trained on and how")
    p.add_argument("--models", type=Path, metavar="DIR",
                   help="model store folder (default: <cache folder>/models)")
    p.add_argument("--json", action="store_true",
                   help="print each folder with its whole training record (model.json) as JSON")
    p.set_defaults(func=list_main)


def list_main(args) -> int:
    from tabulate import tabulate

    from vinebench.errors import VinebenchError
    from vinebench.train.modelstore import ModelStore

    store = ModelStore(args.models)
    if args.models is not None and not store.root.is_dir():
        raise VinebenchError(f"--models {store.root}: no such folder (`vinebench train ... "
                             f"--models {store.root}` makes it)")
    kept = store.kept()
    if args.json:
        print(json.dumps({"root": str(store.root),
                          "models": [{"folder": m.name, "complete": m.record is not None,
                                      "problem": m.problem, "record": m.record} for m in kept]},
                         indent=2, allow_nan=False))
        return 0
    if not kept:
        print(f"no trained models in {store.root}; `vinebench train --method M --protocol P` "
              "trains one")
        return 0
    rows = []
    for m in kept:
        r = m.summary()
        seconds = r["train_seconds"]
        rows.append({"method": r["method"], "recipe": r["recipe"], "seed": r["seed"],
                     "epochs": r["epochs"], "dataset": r["dataset"],
                     "fingerprint": (r["fingerprint"] or "")[:12] or None,
                     "protocol": r["protocol"], "cells": ", ".join(r["cells"] or []) or None,
                     "scans": r["training scans"],
                     "trained": None if seconds is None else f"{seconds:.0f} s",
                     "sha256": (r["sha256"] or "")[:16] or None,
                     "folder": m.name if m.problem is None else f"{m.name} ({m.problem})"})
    print(tabulate(rows, headers="keys", missingval="-"))
    print(f"{sum(m.record is not None for m in kept)} complete of {len(kept)} model folders in "
          f"{store.root}")
    return 0
