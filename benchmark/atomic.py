"""Write files so that a reader sees the old content or the new, never half of it, with the
permissions the user's umask gives (temporary files start private)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vinebench.errors import FileSystemError, file_system_error
from vinebench.tempdirs import make_temp_dir

TMP_MARK = ".tmp-"


def umask() -> int:
    """This process's umask (read without changing it where /proc tells it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def as_umask_allows(path: Path | str, directory: bool = False) -> None:
    """Give a file (0666) or folder (0777) made by tempfile the mode the umask allows."""
    os.chmod(path, (0o777 if directory else 0o666) & ~umask())


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TMP_MARK}", dir=path.parent)
    except OSError as exc:
        raise file_system_error(exc, "write", path) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        as_umask_allows(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise file_system_error(exc, "write", path) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def check_writable(path: Path | str, what: str, fix: str = "") -> Path:
    """Refuse, before any work, a folder that cannot be written to: a file in its place, a
    read-only or unwritable folder (tried by writing a probe file into it, or into the nearest
    folder above it when it does not exist yet)."""
    path = Path(path)
    fix = fix or "pass a folder you can write to"
    if path.exists() and not path.is_dir():
        raise FileSystemError(f"{what} {path} is a file, not a folder: {fix}")
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        raise FileSystemError(f"{what} {path} lies under {existing}, which is a file: {fix}")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".vinebench-probe{TMP_MARK}", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise FileSystemError(f"{what} {path} cannot be written to ({exc.strerror}): {fix}") from None
    return path


def check_new_folder(path: Path | str, what: str) -> Path:
    """Refuse a `path` that is a file or a folder with something in it: a folder that will be
    built whole (`new_folder`) must be absent or empty."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FileSystemError(f"{what} {path} is a file, not a folder: pass a new folder")
    if path.exists() and any(path.iterdir()):
        raise FileSystemError(f"{what} {path} exists and is not empty: pass a new folder")
    return path


def build_dir(parent: Path, prefix: str, what: str) -> Path:
    """A new temporary folder in `parent` (created if need be) to build something in, with the
    permissions the umask gives; the leftovers of killed processes there are removed first."""
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = make_temp_dir(parent, prefix)
    except OSError as exc:
        raise file_system_error(exc, f"write {what} into", parent) from None
    as_umask_allows(tmp, directory=True)
    return tmp


@contextmanager
def new_folder(path: Path | str, prefix: str, what: str) -> Iterator[Path]:
    """Build the folder `path` whole or not at all: the block writes into a temporary sibling,
    renamed to `path` when the block ends; on an error, Ctrl-C or SIGTERM the sibling is removed
    and `path` stays as it was (absent or empty)."""
    path = check_new_folder(path, what)
    tmp = build_dir(path.parent, prefix, what)
    try:
        yield tmp
        if path.exists():
            path.rmdir()
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
