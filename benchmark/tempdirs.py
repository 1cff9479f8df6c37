"""Temporary folders named after the process that made them, so that the leftovers of a killed
process can be told from those of one still at work, and removed."""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale(folder: Path | str, prefix: str) -> list[Path]:
    """Remove the folders `prefix<pid>-...` in `folder` whose process no longer exists."""
    folder = Path(folder)
    pattern = re.compile(re.escape(prefix) + r"(\d+)-")
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = pattern.match(entry.name)
        if m and entry.is_dir() and not _alive(int(m.group(1))):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def make_temp_dir(folder: Path | str | None, prefix: str) -> Path:
    """A new folder `prefix<pid>-<random>` in `folder` (the system's temporary folder if None),
    after removing the ones killed processes left there."""
    folder = Path(folder) if folder is not None else Path(tempfile.gettempdir())
    remove_stale(folder, prefix)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-", dir=folder))
