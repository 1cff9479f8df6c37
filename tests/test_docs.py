"""README.md and docs/ name only what exists: every relative link (file and anchor), every
repository path and vinebench module in backticks, every `vinebench` command and flag (checked
against the real argparse parsers), every pytest marker in a `pytest -m` expression. The README's
standings table is the one the committed records give."""

from __future__ import annotations

import argparse
import difflib
import importlib
import re
import shlex
import subprocess
import tomllib
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Documented ahead of their code: (vinebench command words, flag; "" the command itself), and
# ("pytest -m", marker).
PENDING_FLAGS: set[tuple[str, str]] = set()
_MARKERS = "pytest -m"  # the command words of a pending marker

_FENCE = re.compile(r"^\s*(```|~~~)")
_CODE_SPAN = re.compile(r"(`+)(.+?)\1")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_LONG_FLAG = re.compile(r"(?<![\w-])--[A-Za-z][\w-]*")
_MODULE = re.compile(r"^(vinebench(?:\.[A-Za-z_]\w*)+)(?:\(.*\))?$")
_PLACEHOLDER = re.compile(r"[<>*{}|$\[\]()…]|\.\.\.")
_SEPARATORS = re.compile(r"&&|\|\||;|(?<=\s)\|(?=\s)")


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@cache
def top_level() -> frozenset[str]:
    """The repository's top-level entries (what a fresh clone has), from git when it can say."""
    try:
        tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                                 check=True).stdout.split()
        names = {p.split("/")[0] for p in tracked}
    except (OSError, subprocess.CalledProcessError):
        names = set()
    return frozenset((names | {"docs"}) if names else {p.name for p in ROOT.iterdir()})


@cache
def parser() -> argparse.ArgumentParser:
    from vinebench.cli import build_parser

    return build_parser()


@cache
def registered_markers() -> frozenset[str]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    lines = config["tool"]["pytest"]["ini_options"].get("markers", [])
    return frozenset(line.split(":")[0].split("(")[0].strip() for line in lines)


def split_markdown(text: str) -> tuple[list[str], list[str]]:
    """(prose: paragraphs joined into one line each, headings and table rows on their own; code
    lines of fenced blocks)."""
    prose, code, paragraph, fenced = [], [], [], False

    def end_paragraph() -> None:
        if paragraph:
            prose.append(" ".join(paragraph))
            paragraph.clear()

    for line in text.splitlines():
        if _FENCE.match(line):
            end_paragraph()
            fenced = not fenced
        elif fenced:
            code.append(line)
        elif not line.strip() or _HEADING.match(line) or line.lstrip().startswith("|"):
            end_paragraph()
            prose.append(line)
        else:
            paragraph.append(line.strip())
    end_paragraph()
    return prose, code


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "").strip().lower()
    return re.sub(r"\s", "-", re.sub(r"[^\w\s-]", "", text))


def anchors(text: str) -> set[str]:
    found: set[str] = set()
    counts: dict[str, int] = {}
    for line in split_markdown(text)[0]:
        match = _HEADING.match(line)
        if match:
            base = slug(match.group(2))
            n = counts.get(base, 0)
            counts[base] = n + 1
            found.add(base if n == 0 else f"{base}-{n}")
    return found


def link_problems(prose: list[str], where: Path, own_anchors: set[str]) -> list[str]:
    out = []
    for line in prose:
        for target in _LINK.findall(_CODE_SPAN.sub("", line)):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            file = (where.parent / path).resolve() if path else where
            if not file.exists():
                out.append(f"link to {target}: no file {path}")
            elif anchor and file.suffix == ".md":
                names = own_anchors if file == where else anchors(file.read_text(encoding="utf-8"))
                if anchor not in names:
                    out.append(f"link to {target}: no heading #{anchor} in {path or where.name}")
    return out


def path_problem(span: str) -> str | None:
    """The problem of a span that names a repository path, None when it names none or exists."""
    if re.search(r"\s", span) or span.startswith(("-", "/", "~", "http")) or _PLACEHOLDER.search(span):
        return None
    first = span.split("/")[0]
    misspelt = "/" in span and bool(difflib.get_close_matches(first, top_level(), cutoff=0.8))
    named = first in top_level() or misspelt or (first == "vinebench" and "/" in span)
    if named and not (ROOT / span).exists():
        return f"`{span}`: no such path in the repository"
    return None


def module_problem(span: str) -> str | None:
    match = _MODULE.match(span)
    if not match:
        return None
    parts = match.group(1).split(".")
    for n in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:n]))
        except ModuleNotFoundError:
            continue
        for attr in parts[n:]:
            if not hasattr(obj, attr):
                return f"`{span}`: {'.'.join(parts[:n])} has no {attr}"
            obj = getattr(obj, attr)
        return None
    return f"`{span}`: no such module"


@cache
def every_flag() -> frozenset[str]:
    """The long options of every vinebench command, and those pending."""
    found, todo = set(), [parser()]
    while todo:
        p = todo.pop()
        found |= {o for a in p._actions for o in a.option_strings if o.startswith("--")}
        todo += list((_subcommands(p) or {}).values())
    return frozenset(found | {flag for _, flag in PENDING_FLAGS if flag.startswith("--")})


def flag_problem(span: str) -> str | None:
    """A span that is a bare option (`--resume`, `--format ids`) names one some command has."""
    match = re.match(r"--[A-Za-z][\w-]*(?=[\s=]|$)", span)
    if match and match.group(0) not in every_flag():
        return f"`{span}`: no vinebench command has the flag {match.group(0)}"
    return None


def _subcommands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser] | None:
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return None


def vinebench_problems(words: list[str], text: str) -> list[str]:
    """The problems of one `vinebench ...` command line, `words` its tokens after `vinebench`."""
    command: list[str] = []
    current: argparse.ArgumentParser | None = parser()
    rest = words
    while rest:
        token = rest[0]
        choices = _subcommands(current) if current is not None else None
        if current is not None and choices is None:
            break
        if not re.fullmatch(r"[a-z][a-z0-9_-]*", token):
            if token.isupper() or token == "...":
                return []  # a placeholder for the command: nothing to check against
            break
        if choices is not None and token in choices:
            current = choices[token]
        elif any(c[:len(command) + 1] == (*command, token) for c in
                 (tuple(c.split()) for c, _ in PENDING_FLAGS)):
            current = None
        else:
            return [f"`{text}`: no command vinebench {' '.join([*command, token])}"]
        command.append(token)
        rest = rest[1:]
    name = " ".join(command)
    pending = {flag for c, flag in PENDING_FLAGS if c == name}
    if current is None:
        if "" not in pending:
            return [f"`{text}`: no command vinebench {name}"]
        allowed = pending
    else:
        allowed = {o for a in current._actions for o in a.option_strings} | pending
    return [f"`{text}`: vinebench {name} has no flag {flag}"
            for flag in _LONG_FLAG.findall(" ".join(rest)) if flag not in allowed]


def pytest_problems(words: list[str], text: str) -> list[str]:
    out = []
    for i, word in enumerate(words[:-1]):
        if word == "-m":
            for name in re.findall(r"[A-Za-z_]\w*", words[i + 1]):
                pending = {flag for command, flag in PENDING_FLAGS if command == _MARKERS}
                if name not in {"and", "or", "not"} | registered_markers() | pending:
                    out.append(f"`{text}`: no pytest marker {name!r} (pyproject.toml)")
    return out


def command_problems(line: str) -> list[str]:
    out = []
    for segment in _SEPARATORS.split(line.split(" #")[0]):
        try:
            words = shlex.split(segment.replace("\\|", "|"))
        except ValueError:
            words = segment.split()
        if not words:
            continue
        text = segment.strip()
        if words[0] in ("bash", "sh") and len(words) > 1 and not (ROOT / words[1]).exists():
            out.append(f"`{text}`: no script {words[1]}")
        for i, word in enumerate(words):
            program = i == 0 or words[i - 1] == "-m" or "=" in words[i - 1]
            if word == "vinebench" and program:
                out += vinebench_problems(words[i + 1:], text)
                break
            if word == "pytest" and program:
                out += pytest_problems(words[i + 1:], text)
                break
    return out


def problems(text: str, where: Path) -> list[str]:
    prose, code = split_markdown(text)
    out = link_problems(prose, where, anchors(text))
    for line in prose:
        for _, span in _CODE_SPAN.findall(line):
            span = span.strip()
            out += [p for p in (path_problem(span), module_problem(span), flag_problem(span)) if p]
            out += command_problems(span)
    for line in code:
        out += command_problems(line.strip().removeprefix("$ "))
    return out


@pytest.mark.parametrize("doc", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_doc_names_only_what_exists(doc):
    assert problems(doc.read_text(encoding="utf-8"), doc) == []


def test_docs_has_every_page_the_readme_promises():
    for page in ("data", "twins", "training", "protocols", "records", "reports", "interop",
                 "writing-a-method", "measurements", "reference"):
        assert (ROOT / "docs" / f"{page}.md").is_file(), page


MADE_UP = """\
# A page

## Its `second` heading

Good: [the data page](docs/data.md#what-a-store-guarantees), [here](#its-second-heading),
`benchmark/eval/metrics.py`, `results/twin/`, `vinebench.report.aggregate`,
`vinebench run --method scan_context --protocol tempo_livox_zones --overwrite always`,
`vinebench models list --models DIR`, `sensor_msgs/NavSatFix`, `<cache>/models`,
`model/minkunext.py` (another repository's), `--resume`, `--format ids`.

Bad: [gone](docs/nothere.md), [no anchor](#nowhere), [far anchor](docs/data.md#nowhere),
`benchmark/eval/metric.py`, `benchmrk/cli.py`, `vinebench/regression/grid.py`,
`vinebench.report.nosuch`,
`vinebench run --method scan_context --overwrit always`, `vinebench rn --method x`,
`vinebench models lst`, `--overwirte always`.

```
bash scripts/setup && vinebench train --method minkunext --protocol blt_zones --models DIR
vinebench suite run paper_backbones --shards 1/2     # a comment --not-a-flag
python3 -m pytest -m "not integration and not slo"
bash scripts/setpu
```
"""


def test_checker_catches_each_misnamed_thing():
    found = problems(MADE_UP, ROOT / "README.md")
    expected = [
        "link to docs/nothere.md: no file docs/nothere.md",
        "link to #nowhere: no heading #nowhere in README.md",
        "link to docs/data.md#nowhere: no heading #nowhere in docs/data.md",
        "`benchmark/eval/metric.py`: no such path in the repository",
        "`benchmrk/cli.py`: no such path in the repository",
        "`vinebench/regression/grid.py`: no such path in the repository",
        "`vinebench.report.nosuch`: vinebench.report has no nosuch",
        "`vinebench run --method scan_context --overwrit always`: vinebench run has no flag --overwrit",
        "`vinebench rn --method x`: no command vinebench rn",
        "`vinebench models lst`: no command vinebench models lst",
        "`vinebench suite run paper_backbones --shards 1/2`: vinebench suite run has no flag --shards",
        "`python3 -m pytest -m \"not integration and not slo\"`: no pytest marker 'slo' (pyproject.toml)",
        "`bash scripts/setpu`: no script scripts/setpu",
        "`--overwirte always`: no vinebench command has the flag --overwirte",
    ]
    assert sorted(found) == sorted(expected)


def test_readme_standings_are_the_records():
    from vinebench.report.readme import block_of, standings_markdown

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert block_of(readme, "README.md") == standings_markdown([ROOT / "results" / "twin"]), (
        "README.md's standings differ from results/twin: run python -m vinebench.report.readme")


def test_standings_block_is_replaced_between_its_markers_only():
    from vinebench.report.readme import BEGIN, END, block_of, replace_block

    text = f"# Title\n\nbefore\n{BEGIN}\n| old |\n{END}\nafter\n"
    updated = replace_block(text, "| a |\n|---|\n| 1 |", "R.md")
    assert updated == f"# Title\n\nbefore\n{BEGIN}\n| a |\n|---|\n| 1 |\n{END}\nafter\n"
    assert block_of(updated, "R.md") == "| a |\n|---|\n| 1 |"


@pytest.mark.parametrize("body", ["no markers", "{END}\n{BEGIN}", "{BEGIN}\n{BEGIN}\n{END}",
                                  "{BEGIN}\nno end"])
def test_standings_markers_missing_or_misplaced_are_refused(body):
    from vinebench.errors import VinebenchError
    from vinebench.report.readme import BEGIN, END, replace_block

    with pytest.raises(VinebenchError, match="R.md: needs one line"):
        replace_block(body.format(BEGIN=BEGIN, END=END), "x", "R.md")


def test_standings_command_fails_in_one_line_on_a_readme_without_markers(tmp_path, capsys):
    from vinebench.report.readme import main

    readme = tmp_path / "README.md"
    readme.write_text("# no table here\n")
    assert main([str(readme), "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vinebench: error: {readme}: needs one line") and err.count("\n") == 1
    assert readme.read_text() == "# no table here\n"
