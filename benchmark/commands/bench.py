"""`vinebench bench NAME`: speed benchmarks."""

from __future__ import annotations

import importlib


def register(sub) -> None:
    from vinebench.bench import MODULES

    parser = sub.add_parser("bench", help="measure speed (see `vinebench bench -h`)")
    benches = parser.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name in MODULES:
        importlib.import_module(name).register(benches)
