"""Ctrl-C and SIGTERM held over the work that must not be cut in half (a compiled library's
import), then raised as the command's interruption."""

from __future__ import annotations

import os
import signal
import sys
import threading

import pytest

from vinebench.cli import run_command
from vinebench.interrupts import import_whole, signals_held


@pytest.fixture(autouse=True)
def default_dispositions():
    """Ctrl-C raises KeyboardInterrupt and SIGTERM ends the process, as in an interactive shell,
    whatever this process inherited (a background job of a script starts with SIGINT ignored)."""
    previous = {sig: signal.signal(sig, handler) for sig, handler in
                ((signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, signal.SIG_DFL))}
    yield
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def test_a_sigterm_inside_a_held_block_ends_the_command_when_the_block_ends(capsys):
    steps = []

    def command(args):
        with signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            sum(range(200_000))  # bytecodes in which an unheld signal would have been raised
            steps.append("block finished")
        steps.append("not reached")

    assert run_command(command, None) == 143
    assert steps == ["block finished"]
    assert "terminated; nothing half-written was kept" in capsys.readouterr().err


def test_a_ctrl_c_inside_a_held_block_is_raised_when_the_block_ends(capsys):
    steps = []

    def command(args):
        with signals_held():
            with signals_held():  # nested: only the outermost block lets it through
                os.kill(os.getpid(), signal.SIGINT)
                sum(range(200_000))
            steps.append("inner block finished")
        steps.append("not reached")

    assert run_command(command, None) == 130
    assert steps == ["inner block finished"]
    assert "interrupted; nothing half-written was kept" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_held_block_without_a_signal_changes_nothing():
    before = signal.getsignal(signal.SIGINT)
    with signals_held():
        value = 6 * 7
    assert value == 42 and signal.getsignal(signal.SIGINT) is before


def test_a_held_block_outside_the_main_thread_runs_as_it_is():
    seen = []

    def work():
        with signals_held():  # signal.signal() would raise ValueError in this thread
            seen.append(threading.current_thread() is threading.main_thread())

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert seen == [False]


@pytest.fixture
def self_terminating_module(tmp_path, monkeypatch):
    """A module whose import receives a SIGTERM halfway through its body."""
    name = "vinebench_test_signalled_import"
    (tmp_path / f"{name}.py").write_text(
        "import os, signal\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "sum(range(200_000))\n"
        "COMPLETE = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def test_import_whole_finishes_the_import_before_the_sigterm_ends_the_command(
        self_terminating_module, capsys):
    def command(args):
        import_whole(self_terminating_module)

    assert run_command(command, None) == 143
    assert sys.modules[self_terminating_module].COMPLETE is True
    assert "terminated" in capsys.readouterr().err


def test_a_plain_import_is_cut_in_half_by_the_same_sigterm(self_terminating_module):
    """What import_whole prevents: the module's body stops where the signal lands."""
    import importlib

    def command(args):
        importlib.import_module(self_terminating_module)

    assert run_command(command, None) == 143
    assert self_terminating_module not in sys.modules


def test_import_whole_returns_an_imported_module_as_it_is():
    import json

    assert import_whole("json") is json
