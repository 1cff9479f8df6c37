"""Progress bars on stderr that `--quiet` silences."""

from __future__ import annotations

import sys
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
    """A callable `advance(n)` backed by a tqdm bar (which draws nothing when quiet)."""
    with terminal_bar(total, desc, unit, quiet) as bar:
        yield bar.update
