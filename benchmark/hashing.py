"""Stable content hashes for configs, arrays and files."""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np


def config_hash(config: Any, length: int = 16) -> str:
    """Hash of a JSON-able value, independent of dict key order."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def array_hash(array: np.ndarray, length: int = 32) -> str:
    """Hash of an array's dtype, shape and bytes."""
    array = np.ascontiguousarray(array)
    h = hashlib.blake2b(digest_size=length // 2)
    h.update(f"{array.dtype.str}{array.shape}".encode())
    h.update(array.data)
    return h.hexdigest()


def file_hash(path: Path, length: int = 32) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:length]


_DESCRIPTOR_LIBRARIES = ("numpy", "torch", "open3d", "scikit-learn")


def code_hash(obj: object, length: int = 16) -> str:
    """Hash of the code that computes `obj`'s output: every source file of vinebench's engine and
    methods, the file that defines `obj`'s class (a plugin's), and the versions of the numerical
    libraries. Any change to them changes the hash."""
    import inspect

    source = inspect.getsourcefile(type(obj)) or ""
    return _code_hash(source)[:length]


@functools.lru_cache(maxsize=None)
def _code_hash(extra_source: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    from importlib.util import find_spec

    h = hashlib.sha256()
    # The folders of vinebench and of its methods, found without importing the methods.
    roots = {Path(find_spec(name).origin).parent for name in ("vinebench", "vinebench.methods")}
    files = sorted({f for root in roots for f in root.rglob("*.py")} | (
        {Path(extra_source)} if extra_source else set()))
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for lib in _DESCRIPTOR_LIBRARIES:
        try:
            h.update(f"{lib}={version(lib)};".encode())
        except PackageNotFoundError:
            pass
    return h.hexdigest()
