"""The report's tables as plain rows, each beside the paper's numbers and the difference.

A paper table lists its suite's cells (protocols/suites.py) in the paper's order. Each cell shows
every record made for it (two records of one cell give two rows, told apart by their number), or
one row with the paper's numbers alone when there is none: a missing number is never filled in.
The backbone and seasonal tables add, after the paper's rows, the records of other methods on
their protocols; the dimensionality, prefix and design tables are studies of one network and list
its variants only.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from vinebench.errors import VinebenchError
from vinebench.report import paper
from vinebench.report.aggregate import CI_RESAMPLES, Estimate, ci_unavailable, estimate
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.paper import NOT_PUBLISHED, Published
from vinebench.report.style import device_label

Kind = str  # text | number | delta | interval | count | ref (a record reference, #n)
ZONE_DATASETS = {"blt_zones": "BLT", "tempo_velo_zones": "TEMPO-VINE Velodyne",
                 "tempo_livox_zones": "TEMPO-VINE Livox"}
METRICS = (("r1pct", "R@1%"), ("r1", "R@1"))
NO_RECORD = "no record"
DECIMALS = 2
NOT_TRAINED_GROUP = "trained on / database"
SEPARATE_MINKUNEXT = "the paper's separately trained MinkUNeXt"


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


def random_chance_note(entries: list[Entry]) -> str | None:
    """What Random's Recall@1% is: the chance level of each protocol, which grows with the
    database (its top 1% holds more true matches)."""
    from vinebench.eval.metrics import one_percent

    levels = []
    for entry in entries:
        if entry.spec != "random":
            continue
        est = estimate(entry.record)
        sizes = sorted(p["n_database"] for s in entry.record["splits"] for p in s["pairs"])
        if est is None or not sizes:
            continue
        n = (f"{sizes[0]:,}" if sizes[0] == sizes[-1] else f"{sizes[0]:,} to {sizes[-1]:,}")
        k = {one_percent(sizes[0]), one_percent(sizes[-1])}
        top = "-".join(str(v) for v in sorted(k))
        levels.append(f"{entry.protocol} {rounded(est.r1pct):.{DECIMALS}f} (databases of {n} "
                      f"scans, top {top})")
    if not levels:
        return None
    return ("Random's Recall@1% is the chance level, not a method: it depends on the database "
            "size, since the top 1% of a bigger database holds more of a query's true matches. "
            "Chance level per protocol (Random's Recall@1%): " + "; ".join(levels) + ".")


def seed_spreads(inputs: Inputs) -> dict[str, str]:
    """The seed-spread note of each record in a group of the seeds table (records of one cell
    that differ in their training seed alone), by record reference."""
    from vinebench.report.seeds import seed_groups

    notes = {}
    for group in seed_groups(inputs):
        values = group.values["r1pct"]
        note = (f"seed spread R@1% {rounded(float(values.min())):.{DECIMALS}f} to "
                f"{rounded(float(values.max())):.{DECIMALS}f} over seeds "
                f"{', '.join(map(str, group.seeds))} (seeds table)")
        notes |= dict.fromkeys(group.refs, note)
    return notes


OTHER_TWIN = "another twin"


def flag_fingerprints(table: Table) -> Table:
    """Note the rows whose record was made on another twin (dataset fingerprint: of the scans of
    the protocol's sensor) than the table's twin of that dataset and sensor: the one most of its
    twin records were made on (on a tie, the twin of the first of them)."""
    counts: dict[tuple[str, str], dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for row in table.rows:
        entry = row.get("_entry")
        if entry is not None and entry.synthetic:
            counts[entry.dataset, entry.sensor][str(entry.record["dataset"]["fingerprint"])] += 1
    usual = {ds: max(fps, key=lambda fp: fps[fp]) for ds, fps in counts.items()}
    for row in table.rows:
        entry = row.get("_entry")
        if entry is None or not entry.synthetic:
            continue
        fingerprint = str(entry.record["dataset"]["fingerprint"])
        theirs = usual[entry.dataset, entry.sensor]
        if fingerprint != theirs:
            flag = f"{OTHER_TWIN}: fingerprint {fingerprint[:12]}, not this table's {theirs[:12]}"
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


class Cells:
    """The entries of each (method spec, protocol), in report order. A record of another training
    seed or budget than the recipe's (`Entry.variant`) stands in for its cell only when the cell
    has no record of its own: the seed spread and the budget study show the others."""

    def __init__(self, inputs: Inputs):
        self._by_cell: dict[tuple[str, str], list[Entry]] = defaultdict(list)
        for entry in inputs.entries:
            self._by_cell[(entry.spec, entry.protocol)].append(entry)
        for cell, entries in self._by_cell.items():
            own = [e for e in entries if not e.variant]
            self._by_cell[cell] = own or entries

    def of(self, spec: str, protocol: str) -> list[Entry | None]:
        """The cell's entries, or [None] when it has none (a row with the paper alone)."""
        return list(self._by_cell.get((spec, protocol), [])) or [None]

    def specs_on(self, protocols: tuple[str, ...]) -> list[str]:
        return sorted({spec for spec, proto in self._by_cell if proto in protocols})

    def entries_on(self, protocol: str) -> list[Entry]:
        return [e for (_, proto), es in sorted(self._by_cell.items()) if proto == protocol for e in es]


def _suite(name: str):
    from vinebench.protocols.suites import SUITES

    return SUITES[name]


def method_meta(name: str):
    """The registered method's MethodMeta, None when it is not installed."""
    from vinebench.registry import method_entry

    try:
        return method_entry(name).meta
    except VinebenchError:
        return None


def _variant_number(spec: str, prefix: str) -> int | None:
    from vinebench.registry import parse_method_spec

    _, variant = parse_method_spec(spec)
    if variant and variant.startswith(prefix) and variant[len(prefix):].isdigit():
        return int(variant[len(prefix):])
    return None


def _estimate(entry: Entry | None, ci: bool, split: str | None = None,
              prefix: str | None = None) -> Estimate | None:
    return estimate(entry.record, split, prefix, ci) if entry is not None else None


def backbones(inputs: Inputs, ci: bool) -> Table:
    suite = _suite("paper_backbones")
    cells = Cells(inputs)
    table = Table("backbones", "LPR pipelines on the zone-based protocols (paper: backbone table)",
                  [Column("method", "method"), Column("dataset", "dataset"), *comparison_columns(ci),
                   *RECORD_COLUMNS], notes=standard_notes(ci))
    others = [s for s in cells.specs_on(suite.protocols) if s not in suite.methods]
    spreads = seed_spreads(inputs)
    for spec in (*suite.methods, *others):
        for proto in suite.protocols:
            published = paper.backbones().get((spec, proto), NOT_PUBLISHED)
            for entry in cells.of(spec, proto):
                table.rows.append({"method": spec, "dataset": ZONE_DATASETS[proto],
                                   **comparison(entry, _estimate(entry, ci), published, ci,
                                                spreads)})
    chance = [e for proto in suite.protocols for e in cells.entries_on(proto)]
    return add_notes(flag_fingerprints(table), random_chance_note(chance))


def params(inputs: Inputs, ci: bool) -> Table:
    table = Table("params", "Parameters of the learned methods, in millions (paper: parameter table)",
                  [Column("method", "method"), Column("params", "params (M)", "number"),
                   Column("params_paper", "paper (M)", "number"),
                   Column("params_delta", "Δ (M)", "delta"), Column("source", "counted in")],
                  notes=[f"paper: {paper.PAPER}.",
                         "counted in: the record that gives the count (#n), or the installed code "
                         "when no record of the method gives one."])
    published = paper.params_millions()
    from_records: dict[str, tuple[int, str]] = {}
    for entry in inputs.entries:
        count = entry.record["method"].get("params")
        if entry.learned and isinstance(count, int) and entry.spec not in from_records:
            from_records[entry.spec] = (count, entry.ref)
    for spec in (*published, *sorted(s for s in from_records if s not in published)):
        count, source = from_records.get(spec, (None, ""))
        if count is None:
            meta = method_meta(spec)
            count, source = (meta.params, "code") if meta is not None and meta.params else (None, "")
        ours = count / 1e6 if count is not None else None
        theirs = published.get(spec)
        table.rows.append({"method": spec, "params": ours, "params_paper": theirs,
                           "params_delta": ours - theirs if ours is not None and theirs is not None
                           else None, "source": source or NO_RECORD})
    return table


def dimensionality(inputs: Inputs, ci: bool) -> Table:
    suite = _suite("paper_dimensionality")
    (proto,) = suite.protocols
    cells = Cells(inputs)
    base = method_meta("minkunext")
    table = Table("dimensionality", f"MinkUNeXt output dimensionality, trained on February, on "
                  f"{proto} (paper: dimensionality table)",
                  [Column("dims", "dims", "count"), Column("method", "method"),
                   Column("tested_on", "tested on"), *comparison_columns(ci), *RECORD_COLUMNS],
                  notes=standard_notes(ci))
    for spec in suite.methods:
        dims = _variant_number(spec, "dim") or (base.dim if base is not None else None)
        for campaign in paper.DIMENSIONALITY_CAMPAIGNS:
            published = paper.dimensionality().get((dims, campaign), NOT_PUBLISHED)
            for entry in cells.of(spec, proto):
                table.rows.append({"dims": dims, "method": spec, "tested_on": campaign,
                                   **comparison(entry, _estimate(entry, ci, campaign), published, ci)})
    return flag_fingerprints(table)


def prefixes(inputs: Inputs, ci: bool) -> Table:
    (proto,) = _suite("paper_dimensionality").protocols
    table = Table("prefixes", f"Matryoshka prefixes of MinkUNeXt-VINE on {proto}: the first d "
                  "dimensions of one descriptor",
                  [Column("method", "method"), Column("dims", "prefix dims", "count"),
                   Column("tested_on", "tested on"),
                   *comparison_columns(ci, "paper (separate MinkUNeXt)"), *RECORD_COLUMNS],
                  notes=[f"paper (separate MinkUNeXt): {SEPARATE_MINKUNEXT} at d output "
                         "dimensions, from the paper's dimensionality table (the paper gives no "
                         "prefix table): another network for each d, not a prefix of one "
                         "descriptor; Δ = prefix - that network.",
                         *standard_notes(ci)[1:]])
    nested = [e for e in Cells(inputs).entries_on(proto) if e.record["prefixes"]]
    if not nested:
        meta = method_meta("minkunext_vine")
        dims = sorted(meta.nested_dims if meta is not None else (), reverse=True)
        for d in dims:
            for campaign in paper.DIMENSIONALITY_CAMPAIGNS:
                published = paper.dimensionality().get((d, campaign), NOT_PUBLISHED)
                table.rows.append({"method": "minkunext_vine", "dims": d, "tested_on": campaign,
                                   **comparison(None, None, published, ci)})
    for entry in nested:
        for d in sorted((int(k) for k in entry.record["prefixes"]), reverse=True):
            for campaign in paper.DIMENSIONALITY_CAMPAIGNS:
                published = paper.dimensionality().get((d, campaign), NOT_PUBLISHED)
                est = _estimate(entry, ci, campaign, str(d))
                row = comparison(entry, est, published, ci)
                if est is None and entry.record["schema_version"] < 2:
                    row["notes"] = ", ".join([*entry.notes(), "no per-pair prefix ranks (schema 1)"])
                table.rows.append({"method": entry.spec, "dims": d, "tested_on": campaign, **row})
    return flag_fingerprints(table)


def design(inputs: Inputs, ci: bool) -> Table:
    suite = _suite("paper_design")
    (proto,) = suite.protocols
    cells = Cells(inputs)
    table = Table("design", f"Design choices 1-9 on {proto} (paper: design-choice table)",
                  [Column("id", "ID", "count"), Column("method", "method"), Column("loss", "loss"),
                   Column("dims", "dims", "count"), Column("second", "second descriptor"),
                   Column("quantization", "quantization"), Column("normalization", "normalization"),
                   *comparison_columns(ci), *RECORD_COLUMNS], notes=standard_notes(ci))
    choices = paper.design_choices()
    spreads = seed_spreads(inputs)
    for spec in suite.methods:
        number = _variant_number(spec, "design")
        choice = choices.get(number)
        described = ({"loss": choice.loss, "dims": choice.dims, "second": choice.second_descriptor,
                      "quantization": choice.quantization, "normalization": choice.normalization}
                     if choice is not None else {})
        for entry in cells.of(spec, proto):
            table.rows.append({"id": number, "method": spec, **described,
                               **comparison(entry, _estimate(entry, ci),
                                            choice.published if choice else NOT_PUBLISHED, ci,
                                            spreads)})
    return flag_fingerprints(table)


def published_record(spec: str, protocol: str) -> Published:
    """The paper's numbers of a whole record's cell (the backbone and design tables), or none."""
    if (spec, protocol) in paper.backbones():
        return paper.backbones()[(spec, protocol)]
    suite = _suite("paper_design")
    if spec in suite.methods and protocol in suite.protocols:
        choice = paper.design_choices().get(_variant_number(spec, "design"))
        return choice.published if choice else NOT_PUBLISHED
    return NOT_PUBLISHED


def season_groups(protocol: str) -> list[tuple[str, tuple[str, ...]]]:
    """(label, campaigns) of each group of a seasonal protocol, in matrix order."""
    from vinebench.registry import protocol as get_protocol

    return list(get_protocol(protocol).groups)


def _seasons(name: str, suite_name: str, title: str) -> Callable[[Inputs, bool], Table]:
    def build(inputs: Inputs, ci: bool) -> Table:
        suite = _suite(suite_name)
        (proto,) = suite.protocols
        cells = Cells(inputs)
        labels = [label for label, _ in season_groups(proto)]
        table = Table(name, f"{title} on {proto} (paper: {suite.paper_table.removesuffix('.csv')})",
                      [Column("method", "method"), Column("trained_on", NOT_TRAINED_GROUP),
                       Column("tested_on", "tested on"), *comparison_columns(ci), *RECORD_COLUMNS],
                      notes=[*standard_notes(ci),
                             f"{NOT_TRAINED_GROUP}: the group a learned method was trained on, "
                             "which is also the database searched; for a method that is not "
                             "trained (scan_context, fpfh, random) it is only the database."],
                      group="trained_on")
        others = [s for s in cells.specs_on(suite.protocols) if s not in suite.methods]
        for spec in (*suite.methods, *others):
            published = paper.seasons(name) if spec in suite.methods else {}
            entries = cells.of(spec, proto)
            for entry in entries:
                for train in labels:
                    for test in labels:
                        est = _estimate(entry, ci, f"{train}->{test}")
                        table.rows.append({"method": spec, "trained_on": train, "tested_on": test,
                                           **comparison(entry, est, published.get(
                                               (train, test), NOT_PUBLISHED), ci)})
        return add_notes(flag_fingerprints(table), random_chance_note(cells.entries_on(proto)))

    return build


months = _seasons("months", "paper_months", "Trained on one month, tested on each (5 x 5)")
packages = _seasons("packages", "paper_packages",
                    "Early / Mid / Late packages, trained on one, tested on each (3 x 3)")


def records(inputs: Inputs, ci: bool) -> Table:
    table = Table("records", "The records this report reads",
                  [Column("record", "record", "ref"), Column("method", "method"),
                   Column("protocol", "protocol"), Column("dataset", "dataset"),
                   Column("data", "data"), Column("fingerprint", "fingerprint"),
                   Column("recipe", "recipe"), Column("config", "config hash"),
                   Column("weights", "weights hash"), Column("schema", "schema", "count"),
                   Column("vinebench", "vinebench"), Column("date", "date"),
                   Column("source", "file")],
                  notes=["data: 'synthetic' (a record made on vinebench's simulated twin of the dataset) or "
                         "'real'; recipe: the training recipe of a learned method ('-' for "
                         "methods that are not trained)."])
    for entry in inputs.entries:
        table.rows.append(record_details(entry))
    return table


def record_details(entry: Entry) -> dict:
    rec = entry.record
    prov = rec["provenance"]
    return {"record": entry.ref, "method": entry.spec, "protocol": entry.protocol,
            "dataset": entry.dataset, "data": "synthetic" if entry.synthetic else "real",
            "fingerprint": str(rec["dataset"]["fingerprint"])[:12],
            "recipe": entry.recipe or "-", "config": rec["method"]["config_hash"],
            "weights": str(rec["method"]["weights_hash"])[:12], "schema": rec["schema_version"],
            "vinebench": str(prov.get("vinebench", "")), "date": str(prov.get("date", "")),
            "source": entry.source}


def latency(inputs: Inputs, ci: bool) -> Table:
    table = Table("latency", "Embedding latency per cloud (`vinebench bench latency`)",
                  [Column("method", "method"), Column("device", "device, threads"),
                   Column("input", "input"),
                   Column("points", "points", "count"), Column("median_ms", "median (ms)", "number"),
                   Column("min_ms", "min (ms)", "number"), Column("source", "file")],
                  notes=[f"paper ({paper.PAPER}): " + "; ".join(
                      f"{p.method} about {p.ms:g} ms per cloud between {p.points_from:,} and "
                      f"{p.points_to:,} points on an {p.device}" for p in paper.latency()) + "."])
    for run in inputs.latency:
        for row in sorted(run.rows, key=lambda r: (r["method"], r.get("device", ""), r["points"])):
            table.rows.append({"method": row["method"],
                               "device": device_label(str(row.get("device", "-"))),
                               "input": str(row.get("input", "-")), "points": row["points"],
                               "median_ms": row["median_ms"], "min_ms": row.get("min_ms"),
                               "source": run.source})
    return table


PAPER_TABLES: dict[str, Callable[[Inputs, bool], Table]] = {
    "backbones": backbones, "params": params, "dimensionality": dimensionality,
    "prefixes": prefixes, "design": design, "months": months, "packages": packages,
}
TABLES: dict[str, Callable[[Inputs, bool], Table]] = {**PAPER_TABLES, "latency": latency,
                                                       "records": records}
