"""The leaderboard: every record's cell of the method x protocol grid, and reports/index.html, one
static page (no network: its style and script are inline, its figures relative files) to sort,
filter and follow each cell to the record it comes from."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence

from vinebench.report.aggregate import ci_unavailable, estimate
from vinebench.report.figures import Figure
from vinebench.report.inputs import PAPER_RECIPE, Entry, Inputs
from vinebench.report.render import cell_text, html_table, html_text
from vinebench.report.summary import Summary
from vinebench.report.table import (Column, Table, add_notes, flag_fingerprints, rounded,
                                    standard_notes)
from vinebench.report.tables import (published_record, random_chance_note, record_details,
                                     seed_spreads)

FAMILIES = {"zones": "zones", "run_held_out": "run2-held-out", "one_in_one_out": "one-in-one-out",
            "seasonal": "seasonal"}
FILTERS = (("dataset", "dataset"), ("sensor", "sensor"), ("family", "protocol family"))
# Nothing from the network: only the page's own style and script, and images beside it.
CSP = ("default-src 'none'; style-src 'unsafe-inline'; script-src 'unsafe-inline'; "
       "img-src 'self' data:")
LINKED = ("r1", "r1pct", "r5", "r25", "mrr", "record")
TEXT_FILTER = ("method", "protocol")  # what the text box searches


def anchor(entry: Entry) -> str:
    return f"rec-{entry.key}"


def leaderboard(inputs: Inputs, ci: bool) -> Table:
    columns = [Column("method", "method"), Column("record", "record", "ref"),
               Column("protocol", "protocol"), Column("dataset", "dataset"),
               Column("sensor", "sensor"), Column("family", "family")]
    for key, title in (("r1", "R@1"), ("r1pct", "R@1%")):
        columns.append(Column(key, title, "number"))
        if ci:
            columns.append(Column(f"{key}_ci", f"{title} 95% CI", "interval"))
        columns += [Column(f"{key}_paper", f"{title} paper", "number"),
                    Column(f"{key}_delta", f"{title} Δ", "delta")]
    columns += [Column("r5", "R@5", "number"), Column("r25", "R@25", "number"),
                Column("mrr", "MRR", "number"), Column("queries", "queries", "count"),
                Column("data", "data"), Column("recipe", "recipe"), Column("file", "file")]
    table = Table("leaderboard", "Leaderboard: every record, by protocol, best Recall@1 first",
                  columns, notes=[*standard_notes(ci),
                                  "paper, Δ: the paper's numbers where it publishes the record's "
                                  "whole cell (the backbone and design-choice tables)."])
    rows = []
    spreads = seed_spreads(inputs)
    for entry in inputs.entries:
        est = estimate(entry.record, ci=ci)
        row = {"record": entry.ref, "method": entry.spec, "protocol": entry.protocol,
               "dataset": entry.dataset, "sensor": entry.sensor,
               "family": FAMILIES.get(entry.family, entry.family),
               "data": "synthetic" if entry.synthetic else "real",
               "recipe": entry.recipe or "-", "_entry": entry, "file": entry.source,
               "notes": ", ".join(n for n in (
                   "no per-query ranks (schema 1)" if ci and ci_unavailable(entry.record) else "",
                   spreads.get(entry.ref, "")) if n)}
        if est is not None:
            row |= {"r1": est.r1, "r1pct": est.r1pct, "r5": est.recall_at[4],
                    "r25": est.recall_at[24], "mrr": est.mrr,
                    "queries": est.queries}
            if ci and est.ci:
                row |= {"r1_ci": est.ci["r1"], "r1pct_ci": est.ci["r1pct"]}
        published = published_record(entry.spec, entry.protocol)
        for key in ("r1", "r1pct"):
            ours, theirs = row.get(key), getattr(published, key)
            row[f"{key}_paper"] = theirs
            row[f"{key}_delta"] = rounded(ours) - theirs if None not in (ours, theirs) else None
        rows.append(row)
    rows.sort(key=lambda r: (r["protocol"], r.get("r1") is None, -(r.get("r1") or 0.0),
                             r["method"], r["_entry"].key))
    table.rows = rows
    add_notes(flag_fingerprints(table), random_chance_note(inputs.entries))
    if any(r["notes"] for r in rows):
        table.columns.append(Column("notes", "notes"))
    return table


STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 1.5rem auto;
       max-width: 1600px; padding: 0 1rem; color: #1b1b1b; line-height: 1.4; }
h1 { font-size: 1.6rem; margin-bottom: 0.2rem; } h2 { margin-top: 2rem; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; font-size: 0.85rem; margin: 0.5rem 0; }
th, td { padding: 0.25rem 0.4rem; border-bottom: 1px solid #e5e5e5; text-align: left; white-space: nowrap; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
thead th { background: #f3f5f7; position: sticky; top: 0; }
#leaderboard thead th { cursor: pointer; user-select: none; }
#leaderboard thead th:hover { background: #e4e9ee; }
th[aria-sort="ascending"]::after { content: " \\25B2"; } th[aria-sort="descending"]::after { content: " \\25BC"; }
tbody tr:nth-child(even) { background: #fafbfc; }
.filters { display: flex; gap: 1.2rem; flex-wrap: wrap; align-items: center; margin: 0.8rem 0; }
.filters select { margin-left: 0.3rem; }
.scroll { overflow-x: auto; }
a { color: #0b5cad; }
section.record { border: 1px solid #e0e0e0; border-radius: 6px; padding: 0.4rem 0.9rem; margin: 0.6rem 0; }
section.record:target { border-color: #0b5cad; box-shadow: 0 0 0 3px #cfe3f7; }
section.record h3 { font-size: 1rem; margin: 0.3rem 0; }
dl { display: grid; grid-template-columns: max-content 1fr; gap: 0.1rem 1rem; margin: 0.3rem 0; font-size: 0.85rem; }
dt { color: #555; } dd { margin: 0; font-family: ui-monospace, monospace; word-break: break-all; }
pre { background: #f6f8fa; padding: 0.5rem; font-size: 0.8rem; overflow-x: auto; }
figure { margin: 1rem 0; } figure img { max-width: min(100%, 900px); border: 1px solid #eee; }
.note { color: #555; font-size: 0.85rem; }
.banner { background: #fff4d6; border: 1px solid #e0c36a; border-radius: 6px; padding: 0.5rem 0.8rem;
          margin: 0.6rem 0; }
#summary h2 { margin-top: 1rem; } #summary ul { padding-left: 1.2rem; margin: 0.3rem 0; }
#summary h3 { font-size: 1rem; margin: 0.8rem 0 0.2rem; }
.filters input[type=search] { margin-left: 0.3rem; min-width: 12rem; }
#no-match { color: #8a1c1c; font-weight: 600; }
#leaderboard th:first-child, #leaderboard td:first-child { position: sticky; left: 0; z-index: 1;
  background: #ffffff; box-shadow: 1px 0 0 #d0d0d0; }
#leaderboard thead th:first-child { z-index: 2; background: #f3f5f7; }
#leaderboard tbody tr:nth-child(even) td:first-child { background: #fafbfc; }
.scroll-hint { display: none; color: #555; font-size: 0.85rem; margin: 0.2rem 0; }
@media (max-width: 700px) {
  body { margin: 0.6rem auto; padding: 0 0.6rem; }
  h1 { font-size: 1.3rem; }
  .scroll-hint { display: block; }
  .filters { gap: 0.5rem; }
}
"""

SCRIPT = """
(function () {
  "use strict";
  var table = document.getElementById("leaderboard");
  var body = table.tBodies[0];
  var headers = Array.prototype.slice.call(table.tHead.rows[0].cells);
  var sorted = {column: -1, descending: false};

  function value(row, column, numeric) {
    var cell = row.cells[column];
    if (!numeric) { return cell.textContent; }
    var raw = cell.getAttribute("data-value");
    return raw === null ? null : parseFloat(raw);
  }

  function sortBy(column) {
    var numeric = headers[column].getAttribute("data-kind") === "num";
    var descending = sorted.column === column ? !sorted.descending : numeric;
    var rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = value(a, column, numeric), y = value(b, column, numeric);
      if (x === null || y === null) { return (x === null) - (y === null); }
      var order = numeric ? x - y : (x < y ? -1 : (x > y ? 1 : 0));
      return descending ? -order : order;
    });
    rows.forEach(function (row) { body.appendChild(row); });
    headers.forEach(function (th) { th.removeAttribute("aria-sort"); });
    headers[column].setAttribute("aria-sort", descending ? "descending" : "ascending");
    sorted = {column: column, descending: descending};
  }

  headers.forEach(function (th, column) {
    th.tabIndex = 0;
    th.addEventListener("click", function () { sortBy(column); });
    th.addEventListener("keydown", function (event) {
      if (event.key === "Enter" || event.key === " ") { event.preventDefault(); sortBy(column); }
    });
  });

  var selects = Array.prototype.slice.call(document.querySelectorAll("select[data-filter]"));
  var text = document.getElementById("filter-text");
  var shown = document.getElementById("shown");
  var noMatch = document.getElementById("no-match");
  function applyFilters() {
    var visible = 0;
    var needle = text.value.trim().toLowerCase();
    Array.prototype.forEach.call(body.rows, function (row) {
      var keep = selects.every(function (s) {
        return s.value === "" || row.getAttribute("data-" + s.getAttribute("data-filter")) === s.value;
      }) && (needle === "" || row.getAttribute("data-text").indexOf(needle) !== -1);
      row.hidden = !keep;
      if (keep) { visible += 1; }
    });
    shown.textContent = visible + " of " + body.rows.length + " records shown";
    var active = selects.filter(function (s) { return s.value !== ""; }).map(function (s) {
      return s.getAttribute("data-title") + " = " + s.value;
    });
    if (needle !== "") { active.push("method or protocol containing \u201c" + text.value.trim() + "\u201d"); }
    noMatch.hidden = visible > 0;
    noMatch.textContent = visible > 0 ? "" : "No record has " + active.join(" and ") +
      ": no such record was made. Set a filter back to \u201call\u201d or clear the text to see records.";
  }
  selects.forEach(function (s) { s.addEventListener("change", applyFilters); });
  text.addEventListener("input", applyFilters);
  applyFilters();
})();
"""


def banner(inputs: Inputs) -> str:
    """What the records are, in one sentence for the top of the page."""
    entries = inputs.entries
    synthetic = sum(e.synthetic for e in entries)
    data = ("all on vinebench's synthetic twins of the datasets, not the real vineyards"
            if entries and synthetic == len(entries) else
            f"{synthetic} on vinebench's synthetic twins, {len(entries) - synthetic} on real data")
    recipes = sorted({e.recipe for e in entries if e.recipe is not None})
    training = ""
    if recipes:
        names = ", ".join(f"<code>{html.escape(r)}</code>" for r in recipes)
        reduced = " (a reduced budget, not the paper's training)" if PAPER_RECIPE not in recipes else ""
        training = f"; learned methods trained with the {names} recipe{reduced}"
    return (f'<p class="banner" id="banner" role="note"><strong>{len(entries)} result records, '
            f"{data}{training}.</strong> Read the numbers beside the paper's, not as its "
            "reproduction.</p>")


def summary_html(summary: Summary, pending: Sequence[tuple[str, str]]) -> str:
    esc = html.escape
    parts = ['<section id="summary"><h2>Summary</h2><ul>',
             *(f"<li>{esc(line)}</li>" for line in summary.sentences()), "</ul>"]
    for table in summary.tables():
        parts.append(f"<h3>{esc(table.title)}</h3>"
                     f'<div class="scroll">{html_table(table)}</div>'
                     + "".join(f'<p class="note">{html_text(n)}</p>' for n in table.notes))
    if pending:
        parts.append("<h3>Figures not drawn yet</h3><ul>")
        parts += [f"<li><code>{esc(name)}</code>: waits for {html_text(what)}.</li>" for name, what in pending]
        parts.append("</ul>")
    parts.append("</section>")
    return "".join(parts)


def page(table: Table, inputs: Inputs, figures: Sequence[Figure], paper_tables: Sequence[Table],
         summary: Summary, pending: Sequence[tuple[str, str]], files: dict[str, str]) -> str:
    """reports/index.html: a banner and the summary, the leaderboard, the figures, the paper
    tables and every record; `files` maps each results folder's name in a record's source to
    that folder's path from the page."""
    esc = html.escape
    rows = table.rows
    filters = []
    for key, title in FILTERS:
        options = "".join(f'<option value="{esc(v)}">{esc(v)}</option>'
                          for v in sorted({str(r[key]) for r in rows}))
        filters.append(f'<label>{esc(title)}<select id="filter-{key}" data-filter="{key}" '
                       f'data-title="{esc(title)}"><option value="">all</option>{options}</select></label>')
    filters.append('<label>method or protocol<input type="search" id="filter-text" '
                   'placeholder="e.g. minkunext or zones" autocomplete="off"></label>')

    def row_attrs(row: dict) -> str:
        searched = " ".join(str(row[k]) for k in TEXT_FILTER).lower()
        return " ".join([*(f'data-{key}="{esc(str(row[key]))}"' for key, _ in FILTERS),
                         f'data-text="{esc(searched)}"'])

    def link(row: dict, column: Column) -> str | None:
        if column.key == "file":
            return file_href(row["_entry"], files)
        return f"#{anchor(row['_entry'])}" if column.key in LINKED else None

    parts = [
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
        '<link rel="icon" href="data:,">',
        "<title>vinebench leaderboard</title>", f"<style>{STYLE}</style>", "</head>", "<body>",
        "<h1>vinebench leaderboard</h1>", banner(inputs),
        f'<p class="note">LiDAR place recognition in vineyards: {len(inputs.entries)} result '
        f"records, generated by <code>vinebench report</code>. Click a column to sort by it; "
        f"follow a number to the record it comes from.</p>",
        summary_html(summary, pending),
        "<h2>Standings</h2>",
        f'<div class="filters">{"".join(filters)}<span id="shown"></span></div>',
        '<p id="no-match" role="status" hidden></p>',
        '<p class="scroll-hint" id="scroll-hint">Swipe the table sideways for the numbers '
        "&rarr; (the method column stays in place)</p>",
        '<div class="scroll" id="leaderboard-scroll">', html_table(table, 'id="leaderboard"', row_attrs, link), "</div>",
        *(f'<p class="note">{html_text(note)}</p>' for note in table.notes),
    ]
    if figures:
        parts.append("<h2>Figures</h2>")
        for fig in figures:
            parts.append(f'<figure><img src="figures/{esc(fig.name)}.png" alt="{esc(fig.title)}" '
                         f'loading="lazy"><figcaption>{esc(fig.title)}</figcaption></figure>')
    if paper_tables:
        parts.append("<h2>Beside the paper</h2>")
        for t in paper_tables:
            parts.append(f"<details><summary>{esc(t.title)}</summary>"
                         f'<div class="scroll">{html_table(t)}</div>'
                         + "".join(f'<p class="note">{html_text(n)}</p>' for n in t.notes) + "</details>")
    parts.append("<h2>Records</h2>")
    parts += [_record_section(entry, files) for entry in inputs.entries]
    if inputs.skipped:
        parts.append("<h2>Files skipped</h2><ul>")
        parts += [f"<li><code>{esc(s.source)}</code>: {esc(s.reason)}</li>" for s in inputs.skipped]
        parts.append("</ul>")
    parts += [f"<script>{SCRIPT}</script>", "</body>", "</html>", ""]
    return "\n".join(parts)


def file_href(entry: Entry, files: dict[str, str]) -> str | None:
    """The record's file, relative to the page (None when its folder is not known)."""
    name, _, inside = entry.source.partition("/")
    return f"{files[name]}/{inside}" if name in files else None


def _record_section(entry: Entry, files: dict[str, str]) -> str:
    esc = html.escape
    rec = entry.record
    details = record_details(entry)
    prov = rec["provenance"]
    git = prov.get("git") or {}
    items = [
        ("file", entry.source), ("method", entry.spec), ("protocol", entry.protocol),
        ("protocol hash", rec["protocol"].get("hash")), ("dataset", entry.dataset),
        ("data", details["data"]), ("dataset fingerprint", rec["dataset"]["fingerprint"]),
        ("recipe", details["recipe"]), ("config hash", rec["method"]["config_hash"]),
        ("weights hash", rec["method"]["weights_hash"]),
        ("queries", f"{rec['queries_evaluated']} evaluated, {rec['queries_skipped']} skipped"),
        ("schema", rec["schema_version"]), ("vinebench", prov.get("vinebench")),
        ("git commit", f"{git.get('commit')}{' (dirty)' if git.get('dirty') else ''}"),
        ("device", prov.get("device")), ("seed", prov.get("seed")), ("date", prov.get("date")),
    ]
    rows = "".join(f"<dt>{esc(k)}</dt><dd>{esc(cell_text(v, 'text'))}</dd>" for k, v in items)
    href = file_href(entry, files)
    if href is not None:
        rows = rows.replace(f"<dd>{esc(entry.source)}</dd>",
                            f'<dd><a href="{esc(href)}">{esc(entry.source)}</a></dd>', 1)
    config = json.dumps(rec["method"].get("config", {}), indent=2, sort_keys=True, allow_nan=False)
    return (f'<section class="record" id="{anchor(entry)}"><h3>{esc(entry.ref)} {esc(entry.spec)} on '
            f"{esc(entry.protocol)}</h3><dl>{rows}</dl><details><summary>method config</summary>"
            f"<pre>{esc(config)}</pre></details></section>")
