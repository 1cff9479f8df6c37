"""The files of a whole report: reproducible byte for byte, figures that show something at the
size they are drawn, LaTeX that compiles, a page that needs no network."""

import re
import subprocess

import numpy as np
import pytest

from report_records import sample_results, save, zone_record
from report_tools import need
from vinebench.report.build import build_report


def test_the_same_records_give_the_same_files_byte_for_byte(sample_report, tmp_path, monkeypatch):
    from vinebench.cli import main

    sample_results(tmp_path / "results")
    monkeypatch.chdir(tmp_path)  # the committed report's command, in another folder
    assert main(["report", "--results", "results", "--ci"]) == 0
    again = tmp_path / "reports"
    ours = sorted(p.relative_to(sample_report) for p in sample_report.rglob("*") if p.is_file())
    theirs = sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert ours == theirs
    suffixes = {p.suffix for p in ours}
    assert {".md", ".tex", ".csv", ".html", ".png", ".pdf"} <= suffixes
    differ = [str(p) for p in ours if (sample_report / p).read_bytes() != (again / p).read_bytes()]
    assert differ == []


def test_every_part_is_written(sample_report):
    tables = {p.stem for p in (sample_report / "tables").glob("*.md")}
    assert tables == {"backbones", "params", "dimensionality", "prefixes", "design", "months",
                      "packages", "seeds", "budget", "latency", "records",
                      "vineyard-outcomes-blt_zones", "vineyard-outcomes-tempo_livox_zones"}
    figures = sorted(p.stem for p in (sample_report / "figures").glob("*.png"))
    assert figures == sorted(
        ["curves-blt_zones", "curves-design", "curves-tempo_livox_run2", "curves-tempo_livox_zones",
         "latency", "heatmap-tempo_livox_months-paper", "heatmap-tempo_livox_packages-paper",
         "twin-vs-paper",
         "heatmap-tempo_livox_months-minkunext_vine-0444f0d9",
         "heatmap-tempo_livox_packages-minkunext_vine-11ff56db"])
    assert {p.stem for p in (sample_report / "figures").glob("*.pdf")} == set(figures)
    for name in ("leaderboard.md", "leaderboard.csv", "leaderboard.tex", "index.html", "report.md"):
        assert (sample_report / name).stat().st_size > 500
    report = (sample_report / "report.md").read_text()
    assert "](figures/heatmap-tempo_livox_months-paper.png)" in report


def test_a_new_record_leaves_the_other_records_figure_names_alone(tmp_path):
    results = sample_results(tmp_path / "results")
    build_report([results], tmp_path / "before", only=["months"])
    save(results, zone_record("fpfh", "blt_zones"))  # numbered before every seasonal record
    build_report([results], tmp_path / "after", only=["months"])
    before = sorted(p.name for p in (tmp_path / "before" / "figures").iterdir())
    after = sorted(p.name for p in (tmp_path / "after" / "figures").iterdir())
    assert "heatmap-tempo_livox_months-minkunext_vine-0444f0d9.png" in before
    assert after == before


@pytest.mark.parametrize("name, size", [
    ("heatmap-tempo_livox_months-paper", (1680, 825)),       # 5 x 5, the paper's row only
    # ours, the paper's, and ours - paper below them
    ("heatmap-tempo_livox_months-minkunext_vine-0444f0d9", (1680, 2325)),
    ("heatmap-tempo_livox_packages-paper", (1308, 639)),
    ("twin-vs-paper", (1650, 705)),
    ("curves-tempo_livox_zones", (1125, 720)),
    ("latency", (1125, 720)),
])
def test_figures_are_images_of_the_expected_size_that_show_something(sample_report, name, size):
    from matplotlib.image import imread

    image = imread(sample_report / "figures" / f"{name}.png")
    assert (image.shape[1], image.shape[0]) == size
    rgb = image[..., :3]
    ink = (rgb < 0.9).any(axis=-1).mean()
    assert ink > 0.02, f"{name}: only {ink:.1%} of the pixels are drawn"
    packed = (rgb * 255).astype(np.uint32) @ np.array([1 << 16, 1 << 8, 1], np.uint32)
    assert len(np.unique(packed)) > 50  # colours, not a flat fill
    assert (sample_report / "figures" / f"{name}.pdf").read_bytes().startswith(b"%PDF")


def test_the_page_opens_from_disk_without_network(sample_report):
    page = (sample_report / "index.html").read_text()
    assert not re.search(r"(src|href)=\"(https?:)?//", page)
    assert "<script src" not in page and "<link rel=\"stylesheet\"" not in page
    assert 'src="figures/latency.png"' in page and (sample_report / "figures" / "latency.png").exists()
    assert page.count('<section class="record" id="rec-') == 10


@pytest.mark.integration
def test_every_table_compiles_with_pdflatex(sample_report, tmp_path):
    (pdflatex,) = need("pdflatex")
    inputs = sorted((sample_report / "tables").glob("*.tex")) + [sample_report / "leaderboard.tex"]
    assert {"backbones-no-ci.tex", "months-no-ci.tex", "design-no-ci.tex"} <= {p.name for p in inputs}
    for path in inputs:  # set at its size: never scaled, never below 7 pt (\scriptsize at 10 pt)
        text = path.read_text()
        assert not re.search(r"\\(resizebox|scalebox|scriptsize|tiny)", text), path.name
    months = (sample_report / "tables" / "months.tex").read_text()
    assert months.count("\\begin{table}") == 5  # one float per training month
    assert "\\begin{landscape}" in months  # 14 columns with the intervals
    assert "``Low Cost" in months and "Representation Learning''" in months and '"' not in months
    no_ci = (sample_report / "tables" / "backbones-no-ci.tex").read_text()
    assert "95\\% CI" not in no_ci and "R@1\\% paper" in no_ci
    records = (sample_report / "tables" / "records.tex").read_text()
    assert "\\begin{table}" in records
    seeds = (sample_report / "tables" / "seeds.tex").read_text()  # no rows yet: header and notes
    assert "\\begin{tabular}" in seeds and "No cell has records of several training seeds" in seeds
    doc = tmp_path / "tables.tex"
    doc.write_text("\\documentclass{article}\n\\usepackage[margin=2cm]{geometry}\n"
                   "\\usepackage{booktabs,longtable,pdflscape,array}\n\\begin{document}\n"
                   + "".join(f"\\input{{{p}}}\n\\clearpage\n" for p in inputs)
                   + "\\end{document}\n")
    done = subprocess.run([pdflatex, "-interaction=nonstopmode", "-halt-on-error", doc.name],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    log = (tmp_path / "tables.log").read_text(errors="replace")
    errors = [line for line in log.splitlines() if line.startswith("!")]
    assert done.returncode == 0 and not errors, "\n".join(errors) or done.stdout[-2000:]
    assert (tmp_path / "tables.pdf").stat().st_size > 10_000
    assert "Output written on tables.pdf" in log
