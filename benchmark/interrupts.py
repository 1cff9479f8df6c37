"""SIGTERM handled as Ctrl-C is, and the stretches of work that neither may cut in half.

A compiled library interrupted in the middle of its import is left half-initialised: Open3D's, for
one, then finds its own allocations unreleased when the process exits and ends it with status 1,
whatever the command's exit code was. `import_whole` imports such a library with Ctrl-C and SIGTERM
held until the import is done.
"""

from __future__ import annotations

import importlib
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: every clean-up on the way out runs."""


_terminated = False  # set by SIGTERM: whatever exception it turns into on the way out
_holding = 0         # depth of the `signals_held` blocks open in the main thread
_held: list[type[BaseException]] = []  # what arrived during them, raised when the outermost ends


def terminated() -> bool:
    """Whether a SIGTERM has arrived since `reset`."""
    return _terminated


def reset() -> None:
    global _terminated
    _terminated = False
    _held.clear()


def on_sigterm(signum, frame) -> None:
    """The SIGTERM handler: raises Terminated, or holds it while a `signals_held` block is open."""
    global _terminated
    if _terminated:  # a repeated SIGTERM must not cut short the clean-up of the first
        return
    _terminated = True
    if _holding:
        _held.append(Terminated)
        return
    raise Terminated()


def _on_sigint(signum, frame) -> None:
    _held.append(KeyboardInterrupt)


@contextmanager
def signals_held() -> Iterator[None]:
    """Run the block whole: a Ctrl-C or SIGTERM that arrives meanwhile is raised when it ends.

    Only the main thread receives signals; elsewhere the block runs as it is."""
    global _holding
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigint = signal.getsignal(signal.SIGINT)
    hold_sigint = sigint is signal.default_int_handler
    if hold_sigint:
        signal.signal(signal.SIGINT, _on_sigint)
    _holding += 1
    try:
        yield
    finally:
        _holding -= 1
        if hold_sigint:
            signal.signal(signal.SIGINT, sigint)
        if not _holding and _held:
            pending = _held[0]
            _held.clear()
            raise pending()


def import_whole(name: str) -> ModuleType:
    """importlib.import_module(name), with no Ctrl-C or SIGTERM landing inside the import."""
    if name in sys.modules:  # imported, or being imported by another thread: nothing to hold
        return importlib.import_module(name)
    with signals_held():
        return importlib.import_module(name)
