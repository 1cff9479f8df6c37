"""Progress bars: on stderr, silenced by --quiet, and sparing with a log file."""

from __future__ import annotations

import io
import sys

import pytest

from vinebench import progress


class Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


@pytest.mark.parametrize("tty, redraw", [(True, progress.REDRAW_TERMINAL), (False, progress.REDRAW_LOG)])
def test_a_bar_redraws_less_often_into_a_log_than_on_a_terminal(monkeypatch, tty, redraw):
    stream = Stream(tty)
    monkeypatch.setattr(sys, "stderr", stream)
    with progress.terminal_bar(10, "embedding", "scan") as bar:
        assert bar.mininterval == redraw and bar.maxinterval >= redraw
        bar.update(3)
    assert "embedding" in stream.getvalue()


def test_a_quiet_bar_writes_nothing(monkeypatch):
    stream = Stream(False)
    monkeypatch.setattr(sys, "stderr", stream)
    with progress.progress_bar(10, "embedding", quiet=True) as advance:
        advance(5)
    with progress.terminal_bar(None, "training", "batch", quiet=True) as bar:
        bar.update(2)
    assert stream.getvalue() == ""



def test_a_bar_into_a_log_is_redrawn_while_nothing_advances(monkeypatch):
    """A step of minutes (a twin's campaign, an epoch) still writes its elapsed time to a log."""
    import time

    stream = Stream(False)
    monkeypatch.setattr(sys, "stderr", stream)
    monkeypatch.setattr(progress, "REDRAW_LOG", 0.02)
    with progress.progress_bar(4, "simulating", unit="campaign") as advance:
        advance(1)
        deadline = time.monotonic() + 30
        while stream.getvalue().count("simulating") < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        frames = stream.getvalue().count("simulating")
    assert frames >= 4 and "1/4" in stream.getvalue()
    after = stream.getvalue()
    time.sleep(0.1)
    assert stream.getvalue() == after  # the redraws stop with the bar


def test_a_bar_on_a_terminal_or_quiet_starts_no_redraw_thread(monkeypatch):
    import threading

    for tty, quiet in ((True, False), (False, True)):
        monkeypatch.setattr(sys, "stderr", Stream(tty))
        with progress.progress_bar(2, "embedding", quiet=quiet):
            assert not any(t.name == "progress-heartbeat" for t in threading.enumerate())
