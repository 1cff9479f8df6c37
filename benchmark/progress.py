"""Progress bars on stderr that `--quiet` silences."""

from __future__ import annotations

import sys
import threading
from contextlib import contextmanager
from collections.abc import Callable, Iterator

# Seconds between redraws: a terminal's bar moves smoothly; a log file (stderr redirected) gets a
# line every half minute instead of ten a second over a run of hours.
REDRAW_TERMINAL = 0.1
REDRAW_LOG = 30.0


def terminal_bar(total: int | None, desc: str, unit: str, quiet: bool = False):
    """A tqdm bar on stderr, disabled when quiet, redrawn less often when stderr is not a terminal."""
    from tqdm import tqdm

    redraw = REDRAW_TERMINAL if sys.stderr.isatty() else REDRAW_LOG
    return tqdm(total=total, desc=desc, unit=unit, leave=False, dynamic_ncols=True, file=sys.stderr,
                mininterval=redraw, maxinterval=max(redraw, 10.0), disable=quiet)


@contextmanager
def progress_bar(total: int, desc: str, quiet: bool = False, unit: str = "scan"
                 ) -> Iterator[Callable[[int], None]]:
    """A callable `advance(n)` backed by a tqdm bar (which draws nothing when quiet). Into a log
    the bar is also redrawn every REDRAW_LOG seconds while nothing advances, so a step of many
    minutes still shows its elapsed time."""
    with terminal_bar(total, desc, unit, quiet) as bar:
        if quiet or sys.stderr.isatty():
            yield bar.update
            return
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(REDRAW_LOG):
                bar.refresh()

        beater = threading.Thread(target=beat, name="progress-heartbeat", daemon=True)
        beater.start()
        try:
            yield bar.update
        finally:
            stop.set()
            beater.join()
