"""The one exception family of vinebench: messages a user can act on."""

from __future__ import annotations

import difflib
import errno
from collections.abc import Iterable


# Exit codes of the command line: 0 done; 1 done, but some cells failed (suite run, check, data
# verify); 2 an error (a VinebenchError, or arguments refused), nothing written; 3 done, but some
# inputs were skipped (`data ingest --keep-going`); 130 / 143 interrupted by Ctrl-C / SIGTERM,
# nothing half-written kept.
EXIT_OK = 0
EXIT_FAILED = 1
EXIT_ERROR = 2
EXIT_SKIPPED = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class VinebenchError(Exception):
    """An error caused by input the user can fix; the CLI prints it as one line."""


class UnknownNameError(VinebenchError, KeyError):
    """A method, protocol or other registered name that does not exist."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DataError(VinebenchError):
    """A dataset store, scan or bag that cannot be used as it is."""


class RecordError(VinebenchError):
    """A result record that is malformed or does not match its inputs."""


class FileSystemError(VinebenchError):
    """A file or folder that cannot be read or written (permissions, a full disk, ...)."""


_FIXES = {
    errno.ENOSPC: "free some space there or write somewhere else",
    errno.EDQUOT: "free some space there or write somewhere else",
    errno.EACCES: "pick a folder you may write to",
    errno.EPERM: "pick a folder you may write to",
    errno.EROFS: "the file system is read-only: pick another folder",
    errno.ENOTDIR: "a file stands where a folder is needed: pick another path",
    errno.EISDIR: "a folder stands where a file is needed: pick another path",
    errno.EEXIST: "something already stands there: pick another path",
    errno.ENOENT: "check the path",
}


def file_system_error(exc: OSError, action: str, path: object = None) -> FileSystemError:
    """One line for an OSError: what could not be done to which path, why, and what to do."""
    where = path if path is not None else exc.filename
    why = exc.strerror or str(exc) or type(exc).__name__
    fix = _FIXES.get(exc.errno or 0, "check the path and its permissions")
    target = f"{action} {where}" if where is not None else action
    return FileSystemError(f"cannot {target}: {why}; {fix}")


def closest(name: str, known: Iterable[str], n: int = 3) -> str:
    """The known names closest to `name`, as text for an error message ('' when none is close)."""
    known = list(known)
    matches = difflib.get_close_matches(name, known, n=n, cutoff=0.5)
    if not matches:
        matches = [k for k in known if name.lower() in k.lower() or k.lower() in name.lower()][:n]
    return ", ".join(repr(m) for m in matches)


def unknown_name(message: str, name: str, known: Iterable[str], where: str = "") -> UnknownNameError:
    """The error for a name that is not one of `known`: `message`, then the closest known names
    ('; did you mean ...?'), then where to see them all (`where`, in parentheses)."""
    hint = closest(name, known)
    return UnknownNameError(message + (f"; did you mean {hint}?" if hint else "")
                            + (f" ({where})" if where else ""))
