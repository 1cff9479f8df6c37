"""The `vinebench` command line."""

from __future__ import annotations

import argparse
import importlib
import sys

from vinebench import __version__
from vinebench.errors import VinebenchError


def build_parser() -> argparse.ArgumentParser:
    from vinebench.commands import MODULES

    parser = argparse.ArgumentParser(
        prog="vinebench", description="The reference benchmark for LiDAR place recognition in vineyards.")
    parser.add_argument("--version", action="version", version=f"vinebench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except VinebenchError as exc:
        print(f"vinebench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vinebench: interrupted; nothing half-written was kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
