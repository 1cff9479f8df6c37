"""The `vinebench` subcommands: each module here has `register(subparsers)`."""

MODULES = (
    "vinebench.commands.run",
    "vinebench.commands.listing",
    "vinebench.commands.protocols",
    "vinebench.commands.suite",
    "vinebench.commands.bench",
    "vinebench.commands.data",
    "vinebench.commands.train",
    "vinebench.commands.models",
    "vinebench.commands.export",
    "vinebench.commands.report",
    "vinebench.commands.check",
)
