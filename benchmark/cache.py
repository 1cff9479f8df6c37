"""The descriptor cache: (method, config hash, weights hash, code hash, cloud content hash) ->
descriptor.

Re-scoring a method on data it has already seen needs no re-embedding. The cloud hash is the
checksum every scan read from a store is verified against, so a descriptor is only ever stored
for, and served to, the points it was computed from. One SQLite file, written in small
transactions, so a run killed midway keeps what it had embedded; a file that is not a readable
database is set aside with a warning and the cache starts anew.
"""

from __future__ import annotations

import sqlite3
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vinebench.errors import DataError
from vinebench.paths import CACHE_ENV, cache_dir

# `code` is vinebench.hashing.code_hash of the method: a change to the code that computes a
# descriptor never serves the old one.
_SCHEMA = """
CREATE TABLE IF NOT EXISTS descriptors (
    method TEXT NOT NULL, config TEXT NOT NULL, weights TEXT NOT NULL, code TEXT NOT NULL,
    cloud TEXT NOT NULL, dropped INTEGER NOT NULL, vec BLOB NOT NULL,
    PRIMARY KEY (method, config, weights, code, cloud)
)
"""
Key = tuple[str, str, str, str]  # method, config hash, weights hash, code hash


class DescriptorCache:
    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path else cache_dir() / "descriptors.sqlite"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                self._db = self._connect_when_free()
            except sqlite3.OperationalError:
                raise  # locked by another process past its waits, or not openable: not damage
            except sqlite3.DatabaseError as exc:
                self._set_aside(exc)
                self._db = self._connect()
        except sqlite3.OperationalError as exc:
            if _busy(exc):
                raise DataError(f"the descriptor cache {self.path} stayed locked by another "
                                f"process ({exc}): run again when it has finished, or pass "
                                "--no-cache") from None
            raise DataError(f"the descriptor cache {self.path} cannot be opened ({exc}): set "
                            f"{CACHE_ENV} to a folder you can write to, or pass --no-cache") from None
        except OSError as exc:
            raise DataError(f"the descriptor cache {self.path} cannot be opened ({exc}): set "
                            f"{CACHE_ENV} to a folder you can write to, or pass --no-cache") from None

    def _connect_when_free(self, tries: int = 5) -> sqlite3.Connection:
        """`_connect`, waiting again while another process holds the database: switching it to
        WAL can report it locked at once, without the connection's timeout."""
        for attempt in range(tries):
            try:
                return self._connect()
            except sqlite3.OperationalError as exc:
                if attempt == tries - 1 or not _busy(exc):
                    raise
                time.sleep(0.5 * 2 ** attempt)
        raise AssertionError("unreachable")

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, timeout=60)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            columns = {row[1] for row in db.execute("PRAGMA table_info(descriptors)")}
            if columns and "code" not in columns:  # a cache written before code was in the key
                db.execute("DROP TABLE descriptors")
            db.execute(_SCHEMA)
            db.execute("SELECT COUNT(*) FROM descriptors LIMIT 1").fetchone()
        except BaseException:
            db.close()
            raise
        return db

    def _set_aside(self, exc: Exception) -> None:
        aside = self.path.with_name(f"{self.path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
        self.path.replace(aside)
        for suffix in ("-wal", "-shm"):
            Path(f"{self.path}{suffix}").unlink(missing_ok=True)
        print(f"vinebench: warning: the descriptor cache {self.path} is not a readable database "
              f"({exc}); it was moved to {aside.name} and the cache starts anew",
              file=sys.stderr, flush=True)

    def _damaged(self, exc: sqlite3.DatabaseError) -> DataError:
        return DataError(f"the descriptor cache {self.path} is damaged ({exc}): delete it (it is "
                         "rebuilt as methods run again) or pass --no-cache")

    def get(self, key: Key, clouds: Sequence[str], dim: int
            ) -> dict[str, tuple[np.ndarray, int]]:
        """Cached (descriptor, points dropped) of each cloud hash found."""
        found: dict[str, tuple[np.ndarray, int]] = {}
        clouds = list(clouds)
        for start in range(0, len(clouds), 500):
            part = clouds[start:start + 500]
            marks = ",".join("?" * len(part))
            try:
                rows = self._db.execute(
                    f"SELECT cloud, dropped, vec FROM descriptors WHERE method=? AND config=? "
                    f"AND weights=? AND code=? AND cloud IN ({marks})", (*key, *part)).fetchall()
            except sqlite3.DatabaseError as exc:
                raise self._damaged(exc) from None
            for cloud, dropped, vec in rows:
                arr = np.frombuffer(vec, dtype=np.float32)
                if arr.size == dim:
                    found[cloud] = (arr.copy(), int(dropped))
        return found

    def put(self, key: Key, items: Sequence[tuple[str, np.ndarray, int]]) -> None:
        try:
            with self._db:
                self._db.executemany(
                    "INSERT OR REPLACE INTO descriptors VALUES (?, ?, ?, ?, ?, ?, ?)",
                    [(*key, cloud, int(dropped), np.ascontiguousarray(vec, np.float32).tobytes())
                     for cloud, vec, dropped in items])
        except sqlite3.OperationalError as exc:
            raise DataError(f"cannot write to the descriptor cache {self.path} ({exc}): free "
                            "some space there, or pass --no-cache") from None
        except sqlite3.DatabaseError as exc:
            raise self._damaged(exc) from None

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM descriptors").fetchone()[0])

    def close(self) -> None:
        self._db.close()


def _busy(exc: sqlite3.OperationalError) -> bool:
    return "locked" in str(exc) or "busy" in str(exc)
