"""A report table: its columns and rows, the cells that set our numbers beside the paper's, and
the notes and flags every paper table shares (vinebench.report.tables builds the tables)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field, replace

from vinebench.report import paper
from vinebench.report.aggregate import CI_RESAMPLES, Estimate, ci_unavailable
from vinebench.report.inputs import Entry
from vinebench.report.paper import Published

Kind = str  # text | number | delta | interval | count | ref (a record reference, #n)
METRICS = (("r1pct", "R@1%"), ("r1", "R@1"))
NO_RECORD = "no record"
DECIMALS = 2


@dataclass(frozen=True)
class Column:
    key: str
    title: str
    kind: Kind = "text"


@dataclass
class Table:
    name: str
    title: str
    columns: list[Column]
    rows: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    group: str | None = None  # the column whose values LaTeX sets as one float each


def rounded(value: float) -> float:
    """A number as every table prints it (Markdown, LaTeX, CSV, HTML): DECIMALS places."""
    return round(value, DECIMALS)


def comparison_columns(ci: bool, paper_title: str = "paper") -> list[Column]:
    """Ours, the interval (with --ci), the paper's and the difference, for R@1% and R@1."""
    columns = []
    for key, title in METRICS:
        columns.append(Column(key, title, "number"))
        if ci:
            columns.append(Column(f"{key}_ci", f"{title} 95% CI", "interval"))
        columns += [Column(f"{key}_paper", f"{title} {paper_title}", "number"),
                    Column(f"{key}_delta", f"{title} Δ", "delta")]
    return columns


RECORD_COLUMNS = [Column("record", "record", "ref"), Column("notes", "notes")]


def comparison(entry: Entry | None, est: Estimate | None, published: Published,
               ci: bool, spreads: dict[str, str] | None = None) -> dict:
    """The metric and record cells of one row."""
    row: dict = {}
    for key, _ in METRICS:
        ours = getattr(est, key) if est is not None else None
        theirs = getattr(published, key)
        row[key] = ours
        row[f"{key}_paper"] = theirs
        row[f"{key}_delta"] = (rounded(ours) - theirs if ours is not None and theirs is not None
                               else None)
        if ci:
            row[f"{key}_ci"] = est.ci[key] if est is not None and est.ci else None
    row["record"] = entry.ref if entry is not None else None
    row["_entry"] = entry
    notes = entry.notes() if entry is not None else [NO_RECORD]
    if entry is not None and est is None:
        notes.append("nothing evaluated in this cell")
    if ci and entry is not None and est is not None and ci_unavailable(entry.record):
        notes.append("no per-query ranks (schema 1)")
    if entry is not None and entry.ref in (spreads or {}):
        notes.append(spreads[entry.ref])
    row["notes"] = ", ".join(notes)
    return row


def standard_notes(ci: bool) -> list[str]:
    notes = [f"paper: {paper.PAPER}; Δ = ours - paper, in percentage points, from ours rounded to "
             f"{DECIMALS} places as printed.",
             "Recall in percent, averaged over the (database, query set) pairs of a cell without "
             "weights. '—' is a number that is missing: no record, or not published.",
             "'synthetic twin': a record made on vinebench's simulated twin of the dataset, not the "
             "real data; 'recipe X': a learned method trained with recipe X, not the paper's; "
             "'recipe unknown': the record does not say."]
    if ci:
        notes.append(interval_note())
    return notes


def interval_note() -> str:
    return (f"95% CI: percentile bootstrap ({CI_RESAMPLES:,} seeded resamples) over the queries "
            "of each pair, resampled within the pair; a query scan searched in several databases "
            "is resampled in each of them independently, as if the pairs shared no query scans. "
            "It leaves out the variation between training seeds (each learned cell is one trained "
            "network): a retrained network can differ by more than the interval. Where a cell has "
            "records of several training seeds, their Recall@1% range is given in its notes, "
            "beside the interval, and the seeds table compares the methods over the seeds.")


OTHER_TWIN = "another twin"


def flag_fingerprints(table: Table) -> Table:
    """Note the rows whose record was made on another twin (dataset fingerprint: of the scans of
    the protocol's sensor) than the table's twin of that dataset and sensor: the one its most
    recently made twin record used (what today's twin is, as far as the records know), and among
    records made at the same time the one most of them used (on a tie, the first of them)."""
    seen: dict[tuple[str, str], dict[str, list]] = defaultdict(dict)
    for order, row in enumerate(table.rows):
        entry = row.get("_entry")
        if entry is not None and entry.synthetic:
            fingerprint = str(entry.record["dataset"]["fingerprint"])
            date = str(entry.record.get("provenance", {}).get("date") or "")
            found = seen[entry.dataset, entry.sensor].setdefault(fingerprint, ["", 0, -order])
            found[0], found[1] = max(found[0], date), found[1] + 1
    usual = {ds: max(fps, key=lambda fp: tuple(fps[fp])) for ds, fps in seen.items()}
    for row in table.rows:
        entry = row.get("_entry")
        if entry is None or not entry.synthetic:
            continue
        fingerprint = str(entry.record["dataset"]["fingerprint"])
        theirs = usual[entry.dataset, entry.sensor]
        if fingerprint != theirs:
            flag = f"{OTHER_TWIN} (fingerprint {fingerprint[:12]}; this table's is {theirs[:12]})"
            row["notes"] = ", ".join(n for n in (row.get("notes"), flag) if n)
    return table


def without_intervals(table: Table) -> Table:
    """The table without its interval columns and their note (a variant LaTeX a paper can use)."""
    return replace(table, name=f"{table.name}-no-ci",
                   columns=[c for c in table.columns if c.kind != "interval"],
                   notes=[n for n in table.notes if n != interval_note()])


def add_notes(table: Table, *notes: str | None) -> Table:
    table.notes += [n for n in notes if n]
    return table
