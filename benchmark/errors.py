"""The one exception family of vinebench: messages a user can act on."""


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
