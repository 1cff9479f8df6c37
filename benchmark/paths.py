"""Where vinebench keeps what it can rebuild (the default data sets, the descriptor cache, the
models), and how records name a folder without the machine's paths."""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "VINEBENCH_CACHE"
CACHE_MARK = "<cache>"  # what a record writes for the cache folder (see portable_name)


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


def portable_name(folder: Path | str) -> str:
    """How a record names a folder without this machine's paths: `<cache>/` and the path inside
    the cache folder for a folder under it, else the folder's own name."""
    folder = Path(folder).absolute()
    try:
        inside = folder.resolve().relative_to(cache_dir().absolute().resolve())
    except ValueError:
        return folder.name
    return f"{CACHE_MARK}/{inside.as_posix()}" if inside.parts else CACHE_MARK


def folder_of(name: str | None) -> Path | None:
    """The folder on this machine that a record's `portable_name` names: `<cache>/...` inside this
    machine's cache folder, an absolute path (as older records wrote) as it is; None for a bare
    folder name, whose place a record does not keep."""
    if not name:
        return None
    if name == CACHE_MARK or name.startswith(f"{CACHE_MARK}/"):
        return cache_dir().joinpath(*name.split("/")[1:])
    path = Path(name)
    return path if path.is_absolute() else None

