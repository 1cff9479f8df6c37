"""The `vinebench` command line."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import warnings
from collections.abc import Callable

from vinebench import __version__, interrupts
from vinebench.errors import (EXIT_ERROR, EXIT_INTERRUPTED, EXIT_TERMINATED, VinebenchError,
                              file_system_error)


class _Parser(argparse.ArgumentParser):
    """Bad arguments are one line, as every other error is (the usage is in --help)."""

    def error(self, message: str):
        self.exit(EXIT_ERROR, f"vinebench: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    from vinebench.commands import MODULES

    parser = _Parser(
        prog="vinebench", description="The reference benchmark for LiDAR place recognition in vineyards.")
    parser.add_argument("--version", action="version", version=f"vinebench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _quiet_library_warnings() -> None:
    """The numerical and deprecation chatter of numpy, torch and the other libraries is not for
    the user of the command line: vinebench says what matters in its own messages."""
    for category in (RuntimeWarning, UserWarning, FutureWarning, DeprecationWarning):
        warnings.simplefilter("ignore", category)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _quiet_library_warnings()
    return run_command(args.func, args)


def run_command(func: Callable[[argparse.Namespace], int | None], args: argparse.Namespace) -> int:
    """func(args) and its exit code, with SIGTERM handled as Ctrl-C is. A SIGTERM that lands
    while the handler is being put back (after func returned or failed) still ends in 143."""
    interrupts.reset()
    previous = signal.signal(signal.SIGTERM, interrupts.on_sigterm)
    try:
        try:
            return int(func(args) or 0)
        except (KeyboardInterrupt, Exception) as exc:
            return _report(exc)
        finally:
            signal.signal(signal.SIGTERM, previous)
    except interrupts.Terminated as exc:
        return _report(exc)


def _report(exc: BaseException) -> int:
    """One line on stderr for what ended the command, and its exit code."""
    if interrupts.terminated():  # a signal inside a library's import may reach here as another exception
        print("vinebench: terminated; nothing half-written was kept", file=sys.stderr)
        return EXIT_TERMINATED
    if isinstance(exc, KeyboardInterrupt):
        print("vinebench: interrupted; nothing half-written was kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    if isinstance(exc, VinebenchError):
        print(f"vinebench: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    if isinstance(exc, BrokenPipeError):  # the reader of the output went away (`| head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    if isinstance(exc, OSError):
        print(f"vinebench: error: {file_system_error(exc, 'go on')}", file=sys.stderr)
        return EXIT_ERROR
    raise exc


if __name__ == "__main__":
    sys.exit(main())
