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

