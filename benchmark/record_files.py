"""The content-named files beside a result record (`<stem><mark><sha16><suffix>`): written under
their content's name, named by a field of the record's JSON with their SHA-256, read back checked
against it, and listed (vinebench.results keeps the detail sidecar and the top-1 file so)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vinebench.atomic import TMP_MARK, atomic_write_bytes
from vinebench.errors import RecordError


@dataclass(frozen=True)
class Kind:
    """A kind of file beside a record, and how messages speak of it."""

    mark: str    # between the record's stem and the content's hash
    suffix: str
    field: str   # the record's JSON field that names it
    noun: str    # what it is, in "field ... must name its <noun>"
    what: str    # in "<what> file ... of record ..."
    fix: str     # what to do when it is damaged


def write(path: Path, kind: Kind, data: bytes, written: list[Path]) -> dict:
    """Write `data` beside record `path` under its content's name (unless there already); what
    the record's JSON says of it. A file this call made is added to `written`."""
    digest = hashlib.sha256(data).hexdigest()
    target = path.with_name(f"{path.stem}{kind.mark}{digest[:16]}{kind.suffix}")
    if not target.exists():
        atomic_write_bytes(target, data)
        written.append(target)
    return {"file": target.name, "sha256": digest, "bytes": len(data)}


def beside(path: Path, kind: Kind) -> list[Path]:
    """The files of `kind` beside record `path` (temporary ones left out)."""
    prefix = f"{path.stem}{kind.mark}"
    if not path.parent.is_dir():
        return []
    return sorted(p for p in path.parent.iterdir()
                  if p.name.startswith(prefix) and p.name.endswith(kind.suffix)
                  and TMP_MARK not in p.name)


def named(path: Path, info: Any, kind: Kind) -> Path:
    """The file of `kind` that record `path` names in `info` (its field `kind.field`);
    RecordError unless that is the name of one of the record's own files of that kind."""
    name = info.get("file") if isinstance(info, dict) else None
    if not isinstance(name, str) or Path(name).name != name or not name.startswith(
            f"{path.stem}{kind.mark}"):
        raise RecordError(f"record {path}: field {kind.field!r} must name its {kind.noun} "
                          f"{path.stem}{kind.mark}<sha>{kind.suffix}: rerun with --overwrite always")
    return path.with_name(name)


def read(target: Path, info: dict, kind: Kind, path: Path) -> bytes:
    """The bytes of file `target` of record `path`, checked against the SHA-256 the record gives
    in `info`; FileNotFoundError when it is not there, else RecordError."""
    try:
        data = target.read_bytes()
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise RecordError(f"{kind.what} file {target} of record {path} cannot be read: "
                          f"{exc.strerror}") from None
    if hashlib.sha256(data).hexdigest() != info.get("sha256"):
        raise damaged(kind, target, path, "its SHA-256 differs from the record's")
    return data


def damaged(kind: Kind, target: Path, path: Path, why: str) -> RecordError:
    return RecordError(f"{kind.what} file {target} of record {path} is damaged ({why}): {kind.fix}")
