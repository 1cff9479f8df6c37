"""The one exception family of vinebench: messages a user can act on."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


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
