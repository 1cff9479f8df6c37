"""Row labels from the trajectory, the top-1 outcome of every query, strata, loop closure, the
transferred threshold and the radius sweep, on hand-built stores whose answers are known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import make_store
from vinebench.data.rows import HEADLAND, IN_ROW, UNKNOWN, label_table
from vinebench.data.rows_cache import store_labels
from vinebench.data.store import DatasetStore
from vinebench.eval.evaluate import Descriptors, evaluate
from vinebench.eval.loopclosure import Candidates, at_threshold, scores, transfer
from vinebench.eval.outcomes import ADJACENT_ROW, CORRECT, FAR, SAME_ROW_FAR, QueryContext
from vinebench.protocols.base import EvalPair, Split
from vineyard_stores import CX, CY, LENGTH, three_runs


@pytest.fixture
def rows_store(tmp_path):
    return DatasetStore.open(three_runs(tmp_path / "store"))


def rows_of(table, campaign):
    return np.flatnonzero(table["campaign"].to_numpy() == campaign)


def at(table, rows, x, y):
    """The row of `rows` nearest to local (x, y)."""
    xy = table[["easting", "northing"]].to_numpy()[rows] - [CX, CY]
    return int(rows[np.argmin(np.hypot(*(xy - [x, y]).T))])


def test_passes_and_inter_rows_come_from_the_trajectory(rows_store):
    t = rows_store.table
    labels = label_table(t)
    assert labels.unknown_runs == []
    (axis,) = labels.axes
    assert axis.bearing == pytest.approx(0.0, abs=0.5) and len(axis.inter_rows) == 2
    for campaign in ("2024-02-15", "2024-05-15", "2024-06-15"):
        r = rows_of(t, campaign)
        mid0, mid2 = at(t, r, 0, 20), at(t, r, 2, 20)
        assert labels.place[mid0] == labels.place[mid2] == IN_ROW
        assert labels.inter_row[mid0] != labels.inter_row[mid2]
        assert labels.place[at(t, r, 1.0, LENGTH + 2)] == HEADLAND or \
            labels.place[at(t, r, 1.0, -2)] == HEADLAND
    # the same inter-row in every run
    ids = {int(labels.inter_row[at(t, rows_of(t, c), 0, 20)]) for c in ("2024-02-15", "2024-05-15")}
    assert len(ids) == 1


def test_a_store_without_enough_trajectory_is_unknown_with_one_warning(tmp_path):
    still = np.tile([[CX, CY]], (4, 1)) + np.random.default_rng(0).normal(0, 0.01, (4, 2))
    store = DatasetStore.open(make_store(tmp_path / "s", {("2024-02-15", "run1"): still,
                                                           ("2024-02-15", "run2"): still[:2]}))
    lines = []
    labels = store_labels(store, warn=lines.append)
    assert (labels.place == UNKNOWN).all() and (labels.inter_row == -1).all()
    assert len(lines) == 1 and "no pass found in 2 run(s)" in lines[0] and "unknown" in lines[0]


class ForcedRanker:
    """Ranks by the descriptor (a scan's table row in column 0), except for the queries told
    which database rows come first."""

    def __init__(self, db_rows, first: dict[int, list[int]]):
        self.db_rows, self.first = np.asarray(db_rows), first

    def __call__(self, db, q, k):
        out = []
        for row in q[:, 0].astype(int):
            want = [int(np.flatnonzero(self.db_rows == r)[0]) for r in self.first.get(row, [])]
            rest = [i for i in np.argsort(np.abs(db[:, 1] - q[q[:, 0] == row][0, 1])) if i not in want]
            out.append((want + rest)[:k])
        return np.array(out, dtype=np.int64)


def descriptors(table):
    rows = np.arange(len(table))
    # column 0 names the row; column 1 is the northing, so the default ranking is by place
    return Descriptors(rows, np.c_[rows, table["northing"].to_numpy() - CY].astype(np.float32))


def context(store):
    t = store.table
    return QueryContext(t[["easting", "northing"]].to_numpy(), store_labels(store).for_table(t),
                        t["campaign"].astype(str).to_numpy(), t["month"].to_numpy())


def test_top1_classes_strata_and_the_identities_with_the_recalls(rows_store):
    t = rows_store.table
    a, b, c = (rows_of(t, x) for x in ("2024-02-15", "2024-05-15", "2024-06-15"))
    q_adjacent, q_correct, q_same_far, q_far = (at(t, b, 0, 20), at(t, b, 0, 10), at(t, b, 0, 30),
                                                at(t, b, 2, 15))
    first = {q_adjacent: [at(t, a, 2, 20)], q_correct: [at(t, a, 0, 10)],
             q_same_far: [at(t, a, 0, 5)], q_far: [at(t, a, 0, 35)]}
    queries = np.array([q_adjacent, q_correct, q_same_far, q_far])
    split = Split("s", np.zeros(0, int), (EvalPair("a <- b", a, queries), EvalPair("a <- c", a, c)))
    ranker = lambda db, q, k: ForcedRanker(a, first)(db, q, k)
    plain = evaluate(t, [split], descriptors(t), ranker, 2)
    full = evaluate(t, [split], descriptors(t), ranker, 2, context=context(rows_store))
    # the recalls, MRR and ranks are the same with the new scores
    assert vars(full.summary) == vars(plain.summary)
    assert [p["first_hit"] for p in full.splits[0]["pairs"]] == [p["first_hit"] for p in plain.splits[0]["pairs"]]
    pair = full.splits[0]["pairs"][0]
    assert pair["top1_class"] == [ADJACENT_ROW, CORRECT, SAME_ROW_FAR, FAR]
    assert pair["positive"] == [1, 1, 1, 1]
    s = full.vineyard.summary
    assert sum(s["top1_outcomes"].values()) == pytest.approx(100.0)
    assert s["top1_outcomes"]["correct"] == pytest.approx(s["row_recall_at"][0])
    assert s["top1_outcomes"]["correct"] + s["top1_outcomes"]["adjacent_row"] == pytest.approx(
        full.summary.recall_at[0])
    assert s["radius_sweep"]["5"]["recall_at_1"] == pytest.approx(full.summary.recall_at[0])
    # B drives each inter-row the other way from A: all four of its queries are "reverse"
    # (C drives as A: its in-row queries are "same")
    assert s["strata"]["direction"]["reverse"]["queries"] == 4
    assert s["strata"]["direction"]["reverse"]["recall_at_1"] == 50.0
    assert s["strata"]["direction"]["reverse"]["row_recall_at_1"] == 25.0
    assert s["strata"]["direction"]["same"]["queries"] >= 70
    assert s["strata"]["campaign"]["cross"]["queries"] == full.summary.queries_evaluated
    assert set(s["strata"]["place"]) == {"in_row", "headland"}
    assert s["mrr_found"] >= full.summary.mrr


def test_f1max_pr_auc_and_recall_at_full_precision_on_a_hand_computed_ranking():
    c = Candidates(np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([1, 0, 1, 1, 0], bool),
                   np.array([1, 1, 1, 1, 0], bool))
    got = scores(c)
    # thresholds 0.1 .. 0.5: (P, R) = (1, 1/4), (1/2, 1/4), (2/3, 1/2), (3/4, 3/4), (3/5, 3/4)
    assert got["f1max"] == pytest.approx(0.75) and got["threshold"] == 0.4
    assert got["pr_auc"] == pytest.approx(0.25 * 1 + 0.25 * 2 / 3 + 0.25 * 0.75)
    assert got["recall_at_100_precision"] == pytest.approx(0.25)
    assert got["positives"] == 4 and got["queries"] == 5


def test_a_tie_in_distance_is_one_threshold():
    c = Candidates(np.array([0.2, 0.2, 0.3]), np.array([1, 0, 1], bool), np.array([1, 1, 1], bool))
    got = scores(c)
    assert got["recall_at_100_precision"] == 0.0   # at 0.2 a false positive comes in with the hit
    assert got["f1max"] == pytest.approx(2 * (2 / 3) * (2 / 3) / (4 / 3)) and got["threshold"] == 0.3


def test_the_transferred_threshold_is_the_training_cells_own_f1max_threshold():
    own = Candidates(np.array([0.1, 0.3, 0.5]), np.array([1, 1, 0], bool), np.array([1, 1, 1], bool))
    other = Candidates(np.array([0.2, 0.25, 0.35, 0.6]), np.array([1, 0, 1, 1], bool),
                       np.array([1, 1, 1, 0], bool))
    moved = transfer("seasonal", {}, ["may->may", "may->june"], [own, other])
    (point,) = moved["operating_points"]
    # on may->may: F1 at 0.1 = 2/3 * ... = 0.5, at 0.3 = 0.8, at 0.5 = 2 * (2/3 * 2/3) / (4/3) = 2/3
    assert point["source"] == "may->may" and point["threshold"] == 0.3
    cell = point["cells"]["may->june"]
    # on may->june at 0.3: accepted 0.2 (hit) and 0.25 (miss): precision 1/2, recall 1/3
    assert cell["precision"] == 0.5 and cell["recall"] == pytest.approx(1 / 3)
    assert cell == at_threshold(other, 0.3)
    run2 = transfer("run_held_out", {"train_campaign": "february"}, ["february", "may"], [own, other])
    assert run2["operating_points"][0]["cells"]["may"]["precision"] == 0.5
    assert transfer("zones", {}, ["x"], [own]) is None


def test_data_rows_prints_the_runs_as_json(rows_store, capsys):
    from vinebench.cli import main

    assert main(["data", "rows", str(rows_store.root), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["stores"][0]
    assert doc["sections"][0]["inter_rows"] == 2
    assert [r["passes"] for r in doc["runs"]] == [2, 2, 2]
    assert all(0 < r["headland_pct"] < 20 for r in doc["runs"])


def test_data_rows_refuses_both_or_neither_source(capsys):
    from vinebench.cli import main

    assert main(["data", "rows"]) != 0
    assert "exactly one" in capsys.readouterr().err


@pytest.mark.integration
def test_the_tiny_twins_rows_match_their_layout(tiny_twins_cache, monkeypatch):
    from vinebench.synth import default_store
    from vinebench.synth.rowcheck import check

    monkeypatch.setenv("VINEBENCH_CACHE", str(tiny_twins_cache))
    for dataset in ("tempo-vine", "blt"):
        store = default_store(dataset, "tiny", 0)
        got = check(store.table, store_labels(store), dataset)
        assert got["in_row_correct_pct"] >= 95.0 and got["headland_correct_pct"] >= 95.0, (dataset, got)


def test_a_top1_distance_is_the_shortest_decimal_of_its_float32():
    from vinebench.eval.outcomes import descriptor_distance

    rng = np.random.default_rng(1)
    db = rng.standard_normal((20, 8)).astype(np.float32)
    q = rng.standard_normal((200, 8)).astype(np.float32)
    top1 = rng.integers(0, 20, 200)
    exact = np.linalg.norm(q.astype(np.float64) - db[top1].astype(np.float64), axis=1)
    got = descriptor_distance(db, q, top1, "euclidean")
    assert got.tolist() == [float(str(np.float32(v))) for v in exact]
    assert (got.astype(np.float32) == exact.astype(np.float32)).all()
    cos = 1 - np.einsum("ij,ij->i", q.astype(np.float64), db[top1].astype(np.float64)) / (
        np.linalg.norm(q.astype(np.float64), axis=1) * np.linalg.norm(db[top1].astype(np.float64), axis=1))
    assert np.allclose(descriptor_distance(db, q, top1, "cosine"), cos, atol=1e-6)
