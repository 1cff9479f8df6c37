"""Where vinebench keeps what it can rebuild: the default data sets and the descriptor cache."""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "VINEBENCH_CACHE"


def cache_dir() -> Path:
    """$VINEBENCH_CACHE, else $XDG_CACHE_HOME/vinebench, else ~/.cache/vinebench."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "vinebench"


def writable_cache_dir() -> Path:
    """cache_dir(), refused before any work unless this process can write into it."""
    from vinebench.atomic import check_writable

    return check_writable(cache_dir(), "the cache folder",
                          f"set {CACHE_ENV} to a folder you can write to")
