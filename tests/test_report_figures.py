"""What the report's figures draw, read back from the matplotlib figures: the seasonal curves in a
same-season and a cross-season panel, the twin against the paper with its diagonal."""

from report_records import M, record, save
from vinebench.report import figures as figs
from vinebench.report.inputs import collect
from vinebench.report.style import dataset_colour, method_style

LABELS = ("early", "mid", "late")


def packages_record(spec: str, same: list[int], cross: list[int]) -> dict:
    """A record on the package matrix whose same-season cells have `same` first-hit ranks and
    whose cross-season cells have `cross`, in databases of 100 scans."""
    cells = {f"{a}->{b}": [(f"{a}->{b}", same if a == b else cross, 100)]
             for a in LABELS for b in LABELS}
    return record(spec, "tempo_livox_packages", cells, synthetic=True)


def test_seasonal_curves_split_the_matrix_into_same_season_and_cross_season(tmp_path):
    root = tmp_path / "results"
    save(root, packages_record("scan_context", [0, 0, 0, 0], [M, M, 3, M]))
    save(root, packages_record("random", [M, M, M, 9], [M, M, M, M]))
    entries = sorted(collect([root]).entries, key=lambda e: e.spec)
    splits = figs.season_splits(entries[0])
    assert splits[figs.SAME_SEASON] == ("early->early", "mid->mid", "late->late")
    assert len(splits[figs.CROSS_SEASON]) == 6 and "early->mid" in splits[figs.CROSS_SEASON]
    fig = figs.seasonal_curves("TEMPO-VINE Livox, packages: Recall@N", entries)
    same, cross = fig.axes
    assert same.get_title().startswith("Same season") and cross.get_title().startswith("Cross-season")

    def curve(ax, spec):
        (line,) = [l for l in ax.get_lines() if l.get_label().startswith(spec)]
        return line

    # scan_context: every same-season query first at rank 0; cross-season one query in four at rank 3
    assert curve(same, "scan_context").get_ydata()[0] == 100.0
    assert list(curve(cross, "scan_context").get_ydata()[[0, 3]]) == [0.0, 25.0]
    assert curve(same, "random").get_linestyle() == "--"
    assert curve(same, "random").get_color() == method_style("random").colour
    assert curve(same, "random").get_ydata()[9] == 25.0


def test_twin_against_paper_draws_every_pair_above_or_below_the_diagonal():
    pairs = [figs.Pair("BLT", "scan_context", "r1pct", 95.0, 80.0),
             figs.Pair("BLT", "scan_context", "r1", 80.3, 40.0),
             figs.Pair("TEMPO-VINE Livox", "fpfh", "r1pct", 20.0, 25.0)]
    fig = figs.twin_vs_paper(pairs)
    r1pct, r1 = fig.axes[:2]
    diagonal = r1pct.get_lines()[0]
    assert list(diagonal.get_xdata()) == [0, 100] and list(diagonal.get_ydata()) == [0, 100]
    points = [tuple(c.get_offsets()[0]) for c in r1pct.collections]
    assert sorted(points) == [(25.0, 20.0), (80.0, 95.0)]  # (paper, twin)
    assert [tuple(c.get_offsets()[0]) for c in r1.collections] == [(40.0, 80.3)]
    livox = next(c for c in r1pct.collections if tuple(c.get_offsets()[0]) == (25.0, 20.0))
    from matplotlib.colors import to_hex

    assert to_hex(livox.get_facecolor()[0]) == dataset_colour("TEMPO-VINE Livox")
