"""The descriptor cache: (method, config hash, weights hash, cloud content hash) -> descriptor.

Re-scoring a method on data it has already seen needs no re-embedding. One SQLite file, written
in small transactions, so a run killed midway keeps what it had embedded.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vinebench.paths import cache_dir

_SCHEMA = """
CREATE TABLE IF NOT EXISTS descriptors (
    method TEXT NOT NULL, config TEXT NOT NULL, weights TEXT NOT NULL, cloud TEXT NOT NULL,
    dropped INTEGER NOT NULL, vec BLOB NOT NULL,
    PRIMARY KEY (method, config, weights, cloud)
)
"""


class DescriptorCache:
    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path else cache_dir() / "descriptors.sqlite"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=60)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(_SCHEMA)

    def get(self, key: tuple[str, str, str], clouds: Sequence[str], dim: int
            ) -> dict[str, tuple[np.ndarray, int]]:
        """Cached (descriptor, points dropped) of each cloud hash found."""
        found: dict[str, tuple[np.ndarray, int]] = {}
        clouds = list(clouds)
        for start in range(0, len(clouds), 500):
            part = clouds[start:start + 500]
            marks = ",".join("?" * len(part))
            rows = self._db.execute(
                f"SELECT cloud, dropped, vec FROM descriptors WHERE method=? AND config=? AND "
                f"weights=? AND cloud IN ({marks})", (*key, *part))
            for cloud, dropped, vec in rows:
                arr = np.frombuffer(vec, dtype=np.float32)
                if arr.size == dim:
                    found[cloud] = (arr.copy(), int(dropped))
        return found

    def put(self, key: tuple[str, str, str], items: Sequence[tuple[str, np.ndarray, int]]) -> None:
        with self._db:
            self._db.executemany(
                "INSERT OR REPLACE INTO descriptors VALUES (?, ?, ?, ?, ?, ?)",
                [(*key, cloud, int(dropped), np.ascontiguousarray(vec, np.float32).tobytes())
                 for cloud, vec, dropped in items])

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM descriptors").fetchone()[0])

    def close(self) -> None:
        self._db.close()
