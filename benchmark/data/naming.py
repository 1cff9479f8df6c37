"""Site, section, campaign, date, month and run of a recording, from its file and folder names.

The datasets name things in their paths: TEMPO-VINE's export is vmd/{vineyard|pergola}/<run>/,
BLT's is blt/ktima/<YYYY-MM-DD-hh-mm-ss>/, bags carry dates such as 2022-03-11-12-31-52 or
rosbag2_2022_03_11-12_31_52, and folders name months, runs (run1, run_2) and sections (trellis,
vineyard, pergola). What a path does not say can be set in a small mapping file (JSON or YAML)::

    {"2022-06-14-*": {"run": "run3"},
     "*pergola*":    {"section": "pergola"},
     "bag_0042":     {"campaign": "2023-02-20", "date": "2023-02-20", "run": "run1"}}

Each key is a glob matched (case-insensitively) against the recording's file or folder name and each
of its parent folders' names, or, when it holds a "/", against the end of its path; every matching
entry applies, later ones over earlier ones.
"""

from __future__ import annotations

import datetime as dt
import fnmatch
import json
import re
import unicodedata
from dataclasses import dataclass, field, replace
from pathlib import Path

from vinebench.errors import DataError
from vinebench.sites import SITES

FIELDS = ("site", "section", "campaign", "date", "month", "run")
SECTIONS = ("trellis", "pergola")

_MONTHS = {
    **{m: i for i, m in enumerate(["january", "february", "march", "april", "may", "june", "july",
                                   "august", "september", "october", "november", "december"], 1)},
    **{m: i for i, m in enumerate(["jan", "feb", "mar", "apr", "may", "jun", "jul", "aug", "sep",
                                   "oct", "nov", "dec"], 1)},
    "sept": 9,
    **{m: i for i, m in enumerate(["gennaio", "febbraio", "marzo", "aprile", "maggio", "giugno",
                                   "luglio", "agosto", "settembre", "ottobre", "novembre",
                                   "dicembre"], 1)},
}
_SECTION_WORDS = {"pergola": "pergola", "pergolato": "pergola", "trellis": "trellis",
                  "vineyard": "trellis", "vigneto": "trellis", "espalier": "trellis",
                  "spalliera": "trellis"}
_SITE_WORDS = {"aglie": "aglie", "ktima": "ktima", "gerovassiliou": "ktima",
               "riseholme": "riseholme"}
_DATE = re.compile(r"(?<!\d)(20\d\d)[-_.]?(0[1-9]|1[0-2])[-_.]?(0[1-9]|[12]\d|3[01])"
                   r"(?:[-_T ]?([01]\d|2[0-3])[-_:.]?([0-5]\d)[-_:.]?([0-5]\d))?(?!\d)")
_RUN = re.compile(r"(?:^|[^a-z])run[-_ ]?0*(\d+)(?![0-9])")
# `rosbag record --split` names: <prefix>_<YYYY-MM-DD-hh-mm-ss>_<index>.bag
_SPLIT = re.compile(r"(\d{4}-\d\d-\d\d-\d\d-\d\d-\d\d)_\d+$")
_DEPTH = 6  # path components read, innermost first (outer ones are the user's own folders)


def _ascii(text: str) -> str:
    return unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode().lower()


def _words(part: str) -> list[str]:
    return [w for w in re.split(r"[^a-z]+", _ascii(part)) if w]


@dataclass
class Names:
    """What the names of one recording say; None where they say nothing."""

    site: str | None = None
    section: str | None = None
    campaign: str | None = None
    date: str | None = None
    month: int | None = None
    run: str | None = None
    origin: dict[str, str] = field(default_factory=dict)  # field -> "path", "mapping", ...

    def set(self, name: str, value, origin: str) -> None:
        setattr(self, name, value)
        self.origin[name] = origin


def recording_name(path: Path) -> str:
    """The name of a recording: its file name without the suffix and the split index of
    `rosbag record --split` (..._2022-03-11-12-31-52_3.bag), or its folder name."""
    path = Path(path)
    stem = path.stem if path.is_file() or path.suffix in (".bag", ".mcap", ".db3") else path.name
    return _SPLIT.sub(r"\1", stem) if path.suffix == ".bag" else stem


def parse_path(path: Path) -> Names:
    """Names read from the last few components of a recording's path, the innermost component
    that says something winning."""
    path = Path(path)
    parts = list(path.parts)[-_DEPTH:]
    if parts and "." in parts[-1]:
        parts[-1] = Path(parts[-1]).stem
    names = Names()
    for part in reversed(parts):
        low = _ascii(part)
        words = _words(part)
        if names.date is None:
            m = _DATE.search(low)
            if m:
                names.set("date", f"{m.group(1)}-{m.group(2)}-{m.group(3)}", "path")
                names.set("month", int(m.group(2)), "path")
        if names.month is None:
            month = next((_MONTHS[w] for w in words if w in _MONTHS), None)
            if month is not None:
                names.set("month", month, "path")
        if names.run is None:
            m = _RUN.search(low)
            if m:
                names.set("run", f"run{int(m.group(1))}", "path")
        if names.section is None:
            sec = next((_SECTION_WORDS[w] for w in words if w in _SECTION_WORDS), None)
            if sec:
                names.set("section", sec, "path")
        if names.site is None:
            site = next((_SITE_WORDS[w] for w in words if w in _SITE_WORDS), None)
            if site:
                names.set("site", site, "path")
    if names.date is not None:
        names.set("campaign", names.date, "path")
    return names


@dataclass(frozen=True)
class Mapping:
    """Entries of a mapping file: (pattern, {field: value}) in file order."""

    path: Path | None
    entries: tuple[tuple[str, dict], ...] = ()

    def lookup(self, target: Path) -> dict:
        target = Path(target)
        names = [_ascii(p) for p in target.parts] + [_ascii(target.stem)]
        paths = {_ascii(target.as_posix()), _ascii(target.with_suffix("").as_posix())}
        out: dict = {}
        for pattern, values in self.entries:
            pat = _ascii(pattern)
            if "/" in pat:
                pat = pat.rstrip("/")
                hit = any(fnmatch.fnmatchcase(p, pat) or fnmatch.fnmatchcase(p, "*/" + pat.lstrip("/"))
                          for p in paths)
            else:
                hit = any(fnmatch.fnmatchcase(n, pat) for n in names)
            if hit:
                out.update(values)
        return out


def _check_value(key: str, value, where: str):
    if key == "section":
        value = str(value).lower()
        if value == "vineyard":
            value = "trellis"
        if value not in SECTIONS:
            raise DataError(f"{where}: section {value!r} is neither 'trellis' nor 'pergola'")
        return value
    if key == "month":
        try:
            month = int(value)
        except (TypeError, ValueError):
            month = _MONTHS.get(_ascii(str(value)))
        if month is None or not 1 <= month <= 12:
            raise DataError(f"{where}: month {value!r} is not a month (1-12 or a month name)")
        return month
    if key == "date":
        try:
            return dt.date.fromisoformat(str(value)).isoformat()
        except ValueError:
            raise DataError(f"{where}: date {value!r} is not an ISO date (YYYY-MM-DD)") from None
    if key == "run":
        text = str(value).strip()
        if text.isdigit():
            text = f"run{int(text)}"
        if not text or "/" in text:
            raise DataError(f"{where}: run {value!r} is not a run name (such as run1)")
        return text
    if key == "site":
        text = _ascii(str(value)).strip()
        if not re.fullmatch(r"[a-z0-9][a-z0-9_.-]*", text):
            raise DataError(f"{where}: site {value!r} is not a plain name (such as aglie)")
        return text
    text = str(value).strip()  # campaign
    if not text:
        raise DataError(f"{where}: campaign is empty")
    return text


def load_mapping(path: Path | str | None) -> Mapping:
    """Read a mapping file (JSON, or YAML when the name ends in .yaml/.yml)."""
    if path is None:
        return Mapping(None)
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DataError(f"mapping file {path} cannot be read ({exc.strerror}): check --mapping")
    try:
        if path.suffix in (".yaml", ".yml"):
            from ruamel.yaml import YAML

            doc = YAML(typ="safe").load(text)
        else:
            doc = json.loads(text)
    except Exception as exc:  # noqa: BLE001 - any parse failure is the file's fault
        raise DataError(f"mapping file {path} is not valid {path.suffix.lstrip('.') or 'JSON'} "
                        f"({str(exc).splitlines()[0]}): fix the file") from None
    if not isinstance(doc, dict):
        raise DataError(f"mapping file {path} must hold an object of pattern -> "
                        '{"campaign": ..., "run": ...} entries')
    entries = []
    for pattern, values in doc.items():
        where = f"mapping file {path}, entry {pattern!r}"
        if not isinstance(values, dict):
            raise DataError(f"{where}: the value must be an object such as "
                            '{"run": "run1", "section": "trellis"}')
        unknown = sorted(set(values) - set(FIELDS))
        if unknown:
            raise DataError(f"{where}: unknown key(s) {unknown}; the keys are {', '.join(FIELDS)}")
        entries.append((str(pattern), {k: _check_value(k, v, where) for k, v in values.items()}))
    return Mapping(path, tuple(entries))


def apply_mapping(names: Names, target: Path, mapping: Mapping) -> Names:
    values = mapping.lookup(target)
    if not values:
        return names
    out = replace(names, origin=dict(names.origin))
    for key, value in values.items():
        out.set(key, value, "mapping")
    if "date" in values:
        if "month" not in values:
            out.set("month", int(values["date"][5:7]), "mapping")
        if "campaign" not in values:
            out.set("campaign", values["date"], "mapping")
    return out


def date_from_timestamp(t_seconds: float) -> str | None:
    """The UTC date of an absolute timestamp, None when the clock was not an absolute one."""
    if not 946684800.0 <= t_seconds < 4102444800.0:  # 2000-01-01 .. 2100-01-01
        return None
    return dt.datetime.fromtimestamp(t_seconds, dt.timezone.utc).date().isoformat()


def complete(names: Names, dataset: str, start_s: float | None, where: str) -> Names:
    """Fill what the names left open from the dataset's defaults and the recording's clock; the
    run may stay None (runs are numbered later). Refuses what cannot be told."""
    out = replace(names, origin=dict(names.origin))
    sites = SITES[dataset]
    if out.site is None and len(sites) == 1:
        out.set("site", sites[0], "dataset")
    if out.site in {s for v in SITES.values() for s in v} and out.site not in sites:
        raise DataError(f"{where}: its path names site {out.site!r}, which is not a {dataset} "
                        f"site ({', '.join(sites)}): check --dataset or set site in a --mapping file")
    if out.section is None:
        if dataset == "blt":
            out.set("section", "trellis", "dataset")
        else:
            raise DataError(f"{where}: cannot tell from its name whether it is the trellis or the "
                            "pergola section: put 'trellis' or 'pergola' in the folder name or set "
                            "section in a --mapping file")
    if out.date is None and start_s is not None:
        date = date_from_timestamp(start_s)
        if date is not None:
            out.set("date", date, "timestamps")
            if out.month is None:
                out.set("month", int(date[5:7]), "timestamps")
    if out.campaign is None:
        if out.date is not None:
            out.set("campaign", out.date, out.origin.get("date", "path"))
    if out.campaign is None or out.month is None:
        raise DataError(f"{where}: cannot tell its campaign: its names hold no date and its "
                        "timestamps are not absolute times; set campaign and date in a --mapping "
                        "file")
    if out.date is None:
        out.set("date", "", "unknown")
    return out
