"""What every benchmark shares: options, the printed table and the JSON file."""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from tabulate import tabulate

from vinebench.atomic import atomic_write_text


def add_output_options(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("--output", type=Path, default=Path("runs") / "bench" / f"{name}.json",
                        help="JSON file the results are written to (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the JSON instead of a table")


def machine() -> dict:
    import os

    return {"machine": platform.machine(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "node": platform.node()}


def report(args: argparse.Namespace, name: str, rows: list[dict], extra: dict | None = None,
           table: list[dict] | None = None) -> None:
    """Write {benchmark, date, machine, rows, ...} to --output and print it as JSON, or as a
    table of `table` (default: the rows)."""
    doc = {"benchmark": name, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "machine": machine(), **(extra or {}), "rows": rows}
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    atomic_write_text(args.output, text)
    if args.json:
        print(text, end="")
    else:
        print(tabulate(rows if table is None else table, headers="keys", floatfmt=".4g"))
        print(f"written to {args.output}")
