"""Progress bars on stderr that `--quiet` silences."""

from __future__ import annotations

from contextlib import contextmanager
from collections.abc import Callable, Iterator


@contextmanager
def progress_bar(total: int, desc: str, quiet: bool = False, unit: str = "scan"
                 ) -> Iterator[Callable[[int], None]]:
    """A callable `advance(n)` backed by a tqdm bar (or by nothing when quiet)."""
    if quiet:
        yield lambda n=1: None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, leave=False, dynamic_ncols=True) as bar:
        yield bar.update
