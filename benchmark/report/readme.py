"""The standings table of README.md: the backbone table of the records in results/twin, one row
per method with our number beside the paper's, written between two marker lines of the README.

    python -m vinebench.report.readme [README] [--results DIR]

rewrites the table in place; tests/test_docs.py fails when the README's table is not the one these
records give.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vinebench.atomic import atomic_write_text
from vinebench.errors import VinebenchError
from vinebench.report.inputs import collect
from vinebench.report.render import cell_text
from vinebench.report.table import METRICS, OTHER_TWIN
from vinebench.report.tables import ZONE_DATASETS, backbones

BEGIN = "<!-- standings: written by `python -m vinebench.report.readme`, do not edit by hand -->"
END = "<!-- /standings -->"
DEFAULT_RESULTS = Path("results/twin")


def standings_markdown(folders: list[Path]) -> str:
    """One row per method of the backbone table (a method with two records of a cell gets a
    second row), each cell 'ours (paper)'."""
    from tabulate import tabulate

    table = backbones(collect(folders), ci=False)
    columns = [(dataset, key, f"{dataset} {title}") for dataset in ZONE_DATASETS.values()
               for key, title in METRICS]
    rows: list[dict] = []
    for row in table.rows:
        target = next((r for r in rows if r["method"] == row["method"]
                       and row["dataset"] not in r["cells"]), None)
        if target is None:
            target = {"method": row["method"], "cells": {}, "labels": []}
            rows.append(target)
        target["cells"][row["dataset"]] = row
        for label in row["notes"].split(", "):
            if label.startswith(OTHER_TWIN):  # one cell's, not the method's: say which
                label = f"{row['dataset']} on {label}"
            if label and label not in target["labels"]:
                target["labels"].append(label)

    def cell(found: dict | None, key: str) -> str:
        if found is None:
            return cell_text(None, "number")
        ours, theirs = cell_text(found[key], "number"), cell_text(found[f"{key}_paper"], "number")
        return f"{ours} ({theirs})"

    body = [[r["method"], *(cell(r["cells"].get(dataset), key) for dataset, key, _ in columns),
             ", ".join(r["labels"])] for r in rows]
    return tabulate(body, headers=["method", *(title for _, _, title in columns), "labels"],
                    tablefmt="github", disable_numparse=True)


def _markers(lines: list[str], where: str) -> tuple[int, int]:
    """The line numbers of BEGIN and END, which must each stand once, in that order."""
    if lines.count(BEGIN) != 1 or lines.count(END) != 1 or lines.index(BEGIN) > lines.index(END):
        raise VinebenchError(f"{where}: needs one line {BEGIN!r} and, after it, one line {END!r} "
                             "around the standings table")
    return lines.index(BEGIN), lines.index(END)


def replace_block(text: str, block: str, where: str) -> str:
    """`text` with the lines between BEGIN and END replaced by `block`."""
    lines = text.split("\n")
    start, stop = _markers(lines, where)
    return "\n".join([*lines[:start + 1], block, *lines[stop:]])


def block_of(text: str, where: str) -> str:
    """What stands between BEGIN and END in `text`."""
    lines = text.split("\n")
    start, stop = _markers(lines, where)
    return "\n".join(lines[start + 1:stop])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vinebench.report.readme",
                                     description="Rewrite the standings table of README.md.")
    parser.add_argument("readme", nargs="?", type=Path, default=Path("README.md"))
    parser.add_argument("--results", type=Path, action="append",
                        help=f"results folder (repeatable; default {DEFAULT_RESULTS})")
    args = parser.parse_args(argv)
    try:
        text = args.readme.read_text(encoding="utf-8")
        block_of(text, str(args.readme))  # the markers are checked before any record is read
        updated = replace_block(text, standings_markdown(args.results or [DEFAULT_RESULTS]),
                                str(args.readme))
    except (OSError, VinebenchError) as exc:
        print(f"vinebench: error: {exc}", file=sys.stderr)
        return 2
    if updated != text:
        atomic_write_text(args.readme, updated)
    return 0


if __name__ == "__main__":
    sys.exit(main())
