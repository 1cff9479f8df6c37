"""The lock a writer of a result record holds, so that two processes sharing a results folder
never write one record at once, and whether a process holds it now."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from vinebench.errors import file_system_error


def lock_path(path: Path) -> Path:
    """The lock file a writer of record `path` holds (hidden, beside it, gone when none runs)."""
    return Path(path).with_name(f".{Path(path).name}.lock")


@contextmanager
def writing(path: Path) -> Iterator[None]:
    """Hold the lock of record `path` for the block: one process at a time makes a record, so two
    runs of one cell into a shared results folder never interleave their writes (the second waits,
    then finds the record complete). `running(path)` sees the lock from any process. Folders made
    for the lock are removed again when the block leaves them empty (a run that failed)."""
    from vinebench.locks import exclusive

    path = Path(path)
    made = [p for p in (path.parent, *path.parent.parents) if not p.exists()]  # deepest first
    with ExitStack() as stack:
        stack.callback(_remove_empty, made)  # runs last, after the lock file is gone
        while True:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise file_system_error(exc, "write into", path.parent) from None
            try:
                stack.enter_context(exclusive(
                    lock_path(path), f"record {path}, which another process is making", remove=True))
                break
            except FileNotFoundError:  # a failed run removed the empty folder meanwhile
                continue
        yield


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


def running(path: Path) -> bool:
    """Whether a process is making record `path` now (holds its lock)."""
    from vinebench.locks import held

    return held(lock_path(path))
