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
from dataclasses import dataclass, field

from vinebench.errors import VinebenchError
from vinebench.report import paper
from vinebench.report.aggregate import CI_RESAMPLES, Estimate, ci_unavailable, estimate
from vinebench.report.inputs import Entry, Inputs
from vinebench.report.paper import NOT_PUBLISHED, Published

Kind = str  # text | number | delta | interval | count
ZONE_DATASETS = {"blt_zones": "BLT", "tempo_velo_zones": "TEMPO-VINE Velodyne",
                 "tempo_livox_zones": "TEMPO-VINE Livox"}
METRICS = (("r1pct", "R@1%"), ("r1", "R@1"))
NO_RECORD = "no record"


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


def comparison_columns(ci: bool) -> list[Column]:
    """Ours, the interval (with --ci), the paper's and the difference, for R@1% and R@1."""
    columns = []
    for key, title in METRICS:
        columns.append(Column(key, title, "number"))
        if ci:
            columns.append(Column(f"{key}_ci", f"{title} 95% CI", "interval"))
        columns += [Column(f"{key}_paper", f"{title} paper", "number"),
                    Column(f"{key}_delta", f"{title} Δ", "delta")]
    return columns


RECORD_COLUMNS = [Column("record", "record"), Column("notes", "notes")]


def comparison(entry: Entry | None, est: Estimate | None, published: Published,
               ci: bool) -> dict:
    """The metric and record cells of one row."""
    row: dict = {}
    for key, _ in METRICS:
        ours = getattr(est, key) if est is not None else None
        theirs = getattr(published, key)
        row[key] = ours
        row[f"{key}_paper"] = theirs
        row[f"{key}_delta"] = ours - theirs if ours is not None and theirs is not None else None
        if ci:
            row[f"{key}_ci"] = est.ci[key] if est is not None and est.ci else None
    row["record"] = entry.ref if entry is not None else None
    notes = entry.notes() if entry is not None else [NO_RECORD]
    if entry is not None and est is None:
        notes.append("nothing evaluated in this cell")
    if ci and entry is not None and est is not None and ci_unavailable(entry.record):
        notes.append("no per-query ranks (schema 1)")
    row["notes"] = ", ".join(notes)
    return row


def standard_notes(ci: bool) -> list[str]:
    notes = [f"paper: {paper.PAPER}; Δ = ours - paper, in percentage points.",
             "Recall in percent, averaged over the (database, query set) pairs of a cell without "
             "weights. '—' is a number that is missing: no record, or not published.",
             "'synthetic twin': a record made on vinebench's simulated twin of the dataset, not the "
             "real data; 'recipe X': a learned method trained with recipe X, not the paper's; "
             "'recipe unknown': the record does not say."]
    if ci:
        notes.append(f"95% CI: percentile bootstrap over queries, resampled within each pair "
                     f"(seeded, {CI_RESAMPLES:,} resamples).")
    return notes


class Cells:
    """The entries of each (method spec, protocol), in report order."""

    def __init__(self, inputs: Inputs):
        self._by_cell: dict[tuple[str, str], list[Entry]] = defaultdict(list)
        for entry in inputs.entries:
            self._by_cell[(entry.spec, entry.protocol)].append(entry)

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


def _meta(name: str):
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
    for spec in (*suite.methods, *others):
        for proto in suite.protocols:
            published = paper.backbones().get((spec, proto), NOT_PUBLISHED)
            for entry in cells.of(spec, proto):
                table.rows.append({"method": spec, "dataset": ZONE_DATASETS[proto],
                                   **comparison(entry, _estimate(entry, ci), published, ci)})
    return table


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
            meta = _meta(spec)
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
    base = _meta("minkunext")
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
    return table


def prefixes(inputs: Inputs, ci: bool) -> Table:
    (proto,) = _suite("paper_dimensionality").protocols
    table = Table("prefixes", f"Matryoshka prefixes of MinkUNeXt-VINE on {proto}: the first d "
                  "dimensions of one descriptor",
                  [Column("method", "method"), Column("dims", "prefix dims", "count"),
                   Column("tested_on", "tested on"), *comparison_columns(ci), *RECORD_COLUMNS],
                  notes=["paper: the dimensionality table's MinkUNeXt trained at d dimensions "
                         "(the paper gives no prefix table); Δ = prefix - that network.",
                         *standard_notes(ci)[1:]])
    nested = [e for e in Cells(inputs).entries_on(proto) if e.record["prefixes"]]
    if not nested:
        meta = _meta("minkunext_vine")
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
    return table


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
    for spec in suite.methods:
        number = _variant_number(spec, "design")
        choice = choices.get(number)
        described = ({"loss": choice.loss, "dims": choice.dims, "second": choice.second_descriptor,
                      "quantization": choice.quantization, "normalization": choice.normalization}
                     if choice is not None else {})
        for entry in cells.of(spec, proto):
            table.rows.append({"id": number, "method": spec, **described,
                               **comparison(entry, _estimate(entry, ci),
                                            choice.published if choice else NOT_PUBLISHED, ci)})
    return table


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
                      [Column("method", "method"), Column("trained_on", "trained on"),
                       Column("tested_on", "tested on"), *comparison_columns(ci), *RECORD_COLUMNS],
                      notes=standard_notes(ci))
        others = [s for s in cells.specs_on(suite.protocols) if s not in suite.methods]
        for spec in (*suite.methods, *others):
            published = paper.seasons(name) if spec in suite.methods else {}
            for entry in cells.of(spec, proto):
                for train in labels:
                    for test in labels:
                        est = _estimate(entry, ci, f"{train}->{test}")
                        table.rows.append({"method": spec, "trained_on": train, "tested_on": test,
                                           **comparison(entry, est, published.get(
                                               (train, test), NOT_PUBLISHED), ci)})
        return table

    return build


months = _seasons("months", "paper_months", "Trained on one month, tested on each (5 x 5)")
packages = _seasons("packages", "paper_packages",
                    "Early / Mid / Late packages, trained on one, tested on each (3 x 3)")


def records(inputs: Inputs, ci: bool) -> Table:
    table = Table("records", "The records this report reads",
                  [Column("record", "record"), Column("method", "method"),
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
                  [Column("method", "method"), Column("device", "device"), Column("input", "input"),
                   Column("points", "points", "count"), Column("median_ms", "median (ms)", "number"),
                   Column("min_ms", "min (ms)", "number"), Column("source", "file")],
                  notes=[f"paper ({paper.PAPER}): " + "; ".join(
                      f"{p.method} about {p.ms:g} ms per cloud between {p.points_from:,} and "
                      f"{p.points_to:,} points on an {p.device}" for p in paper.latency()) + "."])
    for run in inputs.latency:
        for row in sorted(run.rows, key=lambda r: (r["method"], r.get("device", ""), r["points"])):
            table.rows.append({"method": row["method"], "device": str(row.get("device", "-")),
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
