"""Stable content hashes for configs, arrays and files."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np


def config_hash(config: Any, length: int = 16) -> str:
    """Hash of a JSON-able value, independent of dict key order."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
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
