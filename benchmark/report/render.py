"""A Table as Markdown (tabulate), booktabs LaTeX, CSV and an HTML fragment."""

from __future__ import annotations

import csv
import html
import io
import re

from vinebench.report.aggregate import Interval
from vinebench.report.table import DECIMALS, Column, Table

MISSING = "—"
TEX_MISSING = "--"
_NUMERIC = ("number", "delta", "interval", "count")
_SORTED_AS_NUMBERS = (*_NUMERIC, "ref")  # a record reference '#12' sorts as 12


def cell_text(value, kind: str, missing: str = MISSING) -> str:
    """A cell as the Markdown, LaTeX and HTML tables print it."""
    if value is None:
        return missing
    if kind == "number":
        return fixed(value)
    if kind == "delta":
        return ("+" if fixed(value)[0] != "-" else "") + fixed(value)
    if kind == "interval":
        return f"[{fixed(value.lo)}, {fixed(value.hi)}]"
    return str(value)


def fixed(value: float) -> str:
    """The one rounding rule of every format: DECIMALS places, '-0.00' printed '0.00'."""
    text = f"{value:.{DECIMALS}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def markdown(table: Table, level: int = 2) -> str:
    from tabulate import tabulate

    body = tabulate([[cell_text(row.get(c.key), c.kind) for c in table.columns] for row in table.rows],
                    headers=[c.title for c in table.columns], tablefmt="github",
                    disable_numparse=True,
                    colalign=["right" if c.kind in _NUMERIC else "left" for c in table.columns])
    notes = "".join(f"- {note}\n" for note in table.notes)
    return f"{'#' * level} {table.title}\n\n{body}\n\n{notes}"


def csv_text(table: Table) -> str:
    """Numbers rounded as the Markdown prints them (`fixed`), empty where missing; an interval
    gives two columns, _lo and _hi."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    header = []
    for c in table.columns:
        header += [f"{c.key}_lo", f"{c.key}_hi"] if c.kind == "interval" else [c.key]
    writer.writerow(header)
    for row in table.rows:
        cells = []
        for c in table.columns:
            value = row.get(c.key)
            if c.kind == "interval":
                cells += [fixed(value.lo), fixed(value.hi)] if isinstance(value, Interval) else ["", ""]
            elif value is None:
                cells.append("")
            elif c.kind in ("number", "delta"):
                cells.append(fixed(value))
            else:
                cells.append(str(value))
        writer.writerow(cells)
    return out.getvalue()


_TEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                "^": r"\textasciicircum{}", "Δ": r"$\Delta$", "—": "--", "<": r"\textless{}",
                ">": r"\textgreater{}"}


_CODE_SPAN = re.compile(r"`([^`]+)`")


def tex_escape(text: str) -> str:
    """Text as TeX sets it: special characters escaped, "quoted" as ``quoted'' and 'quoted' as
    `quoted', a Markdown `code span` in typewriter type, and a spaced hyphen between words
    (ours - paper) as a minus sign."""
    parts = _CODE_SPAN.split(text)  # odd parts: the insides of code spans
    return "".join(rf"\texttt{{{_tex_text(part)}}}" if i % 2 else _tex_text(part)
                   for i, part in enumerate(parts)).replace(" - ", " $-$ ")


def _tex_text(text: str) -> str:
    out, opening = [], True
    for i, ch in enumerate(text):
        if ch == '"':
            out.append("``" if opening else "''")
            opening = not opening
        elif ch == "'" and (i == 0 or text[i - 1] in " ([/"):  # an opening single quote
            out.append("`")
        else:
            out.append(_TEX_SPECIAL.get(ch, ch))
    return "".join(out)


def tex_cell(value, kind: str) -> str:
    text = tex_escape(cell_text(value, kind, TEX_MISSING))
    return text.replace("-", "$-$") if kind in _NUMERIC and value is not None else text


TEX_PACKAGES = "booktabs,longtable,pdflscape,array"
WRAPPED = {"notes": "3.6cm", "source": "4.2cm", "file": "4.2cm"}  # long text, set as a paragraph
LONG_ROWS = 30   # more rows than this: a longtable, which breaks across pages
WIDE_COLUMNS = 8  # more columns than this: a landscape page, set in 8 pt


def latex(table: Table) -> str:
    """Booktabs LaTeX at its natural size, never scaled down (9 pt, 8 pt where it is wide): a
    float per value of the table's group column (one per training month), a longtable where
    long, on a landscape page where wide. Needs \\usepackage{booktabs,longtable,pdflscape,array}; the
    notes go below the last float."""
    wide = len(table.columns) > WIDE_COLUMNS
    size = r"\footnotesize" if wide else r"\small"
    spec = "".join("r" if c.kind in _NUMERIC else (
        f">{{\\raggedright\\arraybackslash}}p{{{WRAPPED[c.key]}}}" if c.key in WRAPPED else "l")
        for c in table.columns)
    head = " & ".join(tex_escape(c.title) for c in table.columns) + r" \\"
    notes = [tex_escape(note) + r"\par" for note in table.notes]
    lines = [f"% {table.title}: generated by vinebench report; needs \\usepackage{{{TEX_PACKAGES}}}"]
    if wide:
        lines.append(r"\begin{landscape}")
    if table.group is None and len(table.rows) > LONG_ROWS:
        lines += [r"\begingroup" + size, f"\\begin{{longtable}}{{{spec}}}",
                  f"\\caption{{{tex_escape(table.title)}}}\\label{{tab:vinebench-{table.name}}}\\\\",
                  r"\toprule", head, r"\midrule", r"\endfirsthead",
                  f"\\multicolumn{{{len(table.columns)}}}{{l}}{{\\emph{{{tex_escape(table.title)}, "
                  r"continued}}\\", r"\toprule", head, r"\midrule", r"\endhead",
                  r"\bottomrule", r"\endfoot"]
        lines += [_tex_row(table, row) for row in table.rows]
        lines += [r"\end{longtable}", r"\par\footnotesize", *notes, r"\endgroup"]
    else:
        groups: dict[str | None, list[dict]] = {}
        for row in table.rows:
            groups.setdefault(None if table.group is None else str(row.get(table.group)),
                              []).append(row)
        for n, (value, rows) in enumerate((groups or {None: []}).items(), 1):
            title = table.title if value is None else f"{table.title}: " \
                f"{next(c.title for c in table.columns if c.key == table.group)} {value}"
            label = table.name if value is None else f"{table.name}-{value}"
            lines += [r"\begin{table}[htbp]", r"\centering", size,
                      f"\\caption{{{tex_escape(title)}}}",
                      f"\\label{{tab:vinebench-{label}}}",
                      f"\\begin{{tabular}}{{{spec}}}", r"\toprule", head, r"\midrule",
                      *(_tex_row(table, row) for row in rows), r"\bottomrule", r"\end{tabular}"]
            if notes and n == max(len(groups), 1):
                lines += [r"\par\smallskip\footnotesize", r"\begin{minipage}{\linewidth}", *notes,
                          r"\end{minipage}"]
            lines.append(r"\end{table}")
    if wide:
        lines.append(r"\end{landscape}")
    lines.append("")
    return "\n".join(lines)


def _tex_row(table: Table, row: dict) -> str:
    cells = [tex_cell(row.get(c.key), c.kind) for c in table.columns]
    cells = [text.replace("/", r"/\allowbreak{}") if c.key in WRAPPED else text
             for c, text in zip(table.columns, cells)]
    return " & ".join(cells) + r" \\"


def html_text(text: str) -> str:
    """Text as HTML: escaped, a Markdown `code span` as <code>."""
    return _CODE_SPAN.sub(r"<code>\1</code>", html.escape(text))


def html_table(table: Table, attrs: str = "", row_attrs=None, cell_link=None) -> str:
    """<table> of the table; `row_attrs(row)` adds attributes to a row, `cell_link(row, column)`
    an href for a cell; numeric cells carry their raw value in data-value for sorting."""
    esc = html.escape
    head = "".join(f'<th data-kind="{"num" if c.kind in _SORTED_AS_NUMBERS else "text"}" scope="col">'
                   f'{esc(c.title)}</th>' for c in table.columns)
    rows = []
    for row in table.rows:
        cells = []
        for c in table.columns:
            cells.append(_html_cell(row, c, cell_link(row, c) if cell_link else None))
        extra = f" {row_attrs(row)}" if row_attrs else ""
        rows.append(f"<tr{extra}>{''.join(cells)}</tr>")
    return (f"<table{(' ' + attrs) if attrs else ''}><thead><tr>{head}</tr></thead>"
            f"<tbody>\n" + "\n".join(rows) + "\n</tbody></table>")


def _html_cell(row: dict, column: Column, href: str | None) -> str:
    value = row.get(column.key)
    text = html.escape(cell_text(value, column.kind))
    sort = ""
    if column.kind in ("number", "delta", "count") and value is not None:
        sort = f' data-value="{float(value)!r}"'
    elif column.kind == "interval" and isinstance(value, Interval):
        sort = f' data-value="{value.lo!r}"'
    elif column.kind == "ref" and value is not None:
        sort = f' data-value="{int(str(value).lstrip("#"))}"'
    if href is not None and value is not None:
        text = f'<a href="{html.escape(href)}">{text}</a>'
    cls = ' class="num"' if column.kind in _NUMERIC else ""
    return f"<td{cls}{sort}>{text}</td>"
