"""Scan files checked whole, and whether they changed since.

A run whose descriptors come from the cache reads no scan, so no checksum stands between a
damaged scan file and its numbers. `check_unchanged` compares each scan file of an opened store
with what was noted when its scans last matched their checksums (size, modification and change
times, inode: a write into the file, or a copy of it, changes them). A file not noted, or changed
since, is checked whole as `vinebench data verify` checks it, and refused when damaged; the
notes are then updated. They live in the cache folder (`verified/`), one file per store folder
and fingerprint; where they cannot be written, every run checks every file again.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from vinebench.atomic import atomic_write_text
from vinebench.data.store import DatasetStore, expected_points
from vinebench.errors import DataError, FileSystemError
from vinebench.paths import cache_dir

NOTES = "verified"


def _signature(st: os.stat_result) -> list[int]:
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev]


def notes_path(store: DatasetStore) -> Path:
    key = hashlib.sha256(f"{Path(store.root).resolve()}\n{store.fingerprint}".encode()).hexdigest()
    return cache_dir() / NOTES / f"{key[:32]}.json"


def _read_notes(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return doc.get("files", {}) if isinstance(doc, dict) and isinstance(doc.get("files"), dict) else {}


def check_unchanged(store: DatasetStore) -> list[str]:
    """Refuse the store if a scan file changed since it was last checked and its scans no longer
    match their checksums; returns the files checked now (empty when none changed)."""
    from vinebench.data.verify import check_file

    path = notes_path(store)
    noted = _read_notes(path)
    now = {rel: _signature(st) for rel, st in store.file_stats.items()}
    changed = sorted(rel for rel, sig in now.items() if noted.get(rel) != sig)
    if not changed:
        return []
    points = expected_points(store.table)
    for rel, rows in store.table[store.table["path"].isin(changed)].groupby("path", sort=True):
        damage = check_file(store.root / rel, rows, points[rel], store.schema)
        if damage is not None:
            raise DataError(f"scan file {damage.file} changed since its scans were last checked "
                            f"and {damage.problem}: the file is damaged; `vinebench data verify "
                            f"{store.root}` lists every damaged file: {store.damage_fix()}")
    try:
        atomic_write_text(path, json.dumps({"store": str(Path(store.root).resolve()),
                                            "fingerprint": store.fingerprint, "files": now},
                                           allow_nan=False) + "\n")
    except FileSystemError:
        pass  # an unwritable cache: checked again next time
    return changed
