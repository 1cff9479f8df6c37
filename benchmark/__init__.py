"""vinebench: the reference benchmark for LiDAR place recognition in vineyards."""

from importlib.metadata import PackageNotFoundError, version as _version

from vinebench.errors import DataError, RecordError, UnknownNameError, VinebenchError

try:
    __version__ = _version("vinebench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["VinebenchError", "UnknownNameError", "DataError", "RecordError", "__version__"]
