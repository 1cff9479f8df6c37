import numpy as np
import pytest

from vinebench.eval.groundtruth import true_matches
from vinebench.eval.metrics import needed_k, one_percent, pair_metrics, summarise


def test_one_percent_rounds_half_to_even_with_a_floor_of_one():
    assert [one_percent(n) for n in (1, 49, 50, 149, 150, 250, 350, 1000)] == [1, 1, 1, 1, 2, 2, 4, 10]
    assert needed_k(4) == 4 and needed_k(100) == 25 and needed_k(5000) == 50


def test_hand_computed_pair_with_a_database_smaller_than_25():
    ranked = np.array([[2, 0, 1, 3], [1, 3, 0, 2], [3, 2, 1, 0], [0, 1, 2, 3]])
    matches = [np.array([0]), np.array([1, 2]), np.array([], dtype=int), np.array([3])]
    m = pair_metrics("a", ranked, matches, n_database=4)
    assert (m.queries_evaluated, m.queries_skipped) == (3, 1)
    third = 100 / 3
    assert m.recall_at[:4] == pytest.approx([third, 2 * third, 2 * third, 100.0])
    assert m.recall_at[4:] == pytest.approx([100.0] * 21)
    assert len(m.recall_at) == 25
    assert m.recall_at_1pct == pytest.approx(third)  # first max(round(4/100), 1) = 1
    assert m.mrr == pytest.approx((1 / 2 + 1 + 1 / 4) / 3)


def test_recall_at_one_percent_looks_at_round_of_a_hundredth_of_the_database():
    # 250 database scans -> the first 2; the true match of query 0 is 2nd, of query 1 is 3rd.
    ranked = np.tile(np.arange(25), (2, 1))
    m = pair_metrics("b", ranked, [np.array([1]), np.array([2])], n_database=250)
    assert m.recall_at_1pct == pytest.approx(50.0)
    assert m.recall_at[0] == 0.0 and m.recall_at[1] == 50.0 and m.recall_at[2] == 100.0


def test_a_match_past_rank_25_is_a_miss_for_mrr():
    ranked = np.tile(np.arange(30), (1, 1))
    m = pair_metrics("c", ranked, [np.array([27])], n_database=3000)
    assert m.recall_at[-1] == 0.0 and m.mrr == 0.0
    assert m.recall_at_1pct == 100.0  # 1 % of 3000 = 30 retrieved


def test_pair_without_any_true_match_is_counted_not_divided_by_zero():
    ranked = np.array([[0, 1], [1, 0]])
    m = pair_metrics("none", ranked, [np.array([], int), np.array([], int)], n_database=2)
    assert m.queries_evaluated == 0 and m.queries_skipped == 2
    assert m.recall_at is None and m.recall_at_1pct is None and m.mrr is None
    s = summarise([m])
    assert s.recall_at is None and s.pairs_without_matches == 1 and s.queries_skipped == 2


def test_summary_is_the_unweighted_mean_over_pairs_with_matches():
    one = pair_metrics("p1", np.array([[0, 1]]), [np.array([0])], 2)
    three = pair_metrics("p2", np.array([[0, 1]] * 3), [np.array([1])] * 3, 2)
    empty = pair_metrics("p3", np.array([[0, 1]]), [np.array([], int)], 2)
    s = summarise([one, three, empty])
    assert s.recall_at[0] == pytest.approx(50.0)  # (100 + 0) / 2, not 25
    assert s.mrr == pytest.approx((1.0 + 0.5) / 2)
    assert (s.queries_evaluated, s.queries_skipped, s.pairs, s.pairs_without_matches) == (4, 1, 3, 1)


def test_true_matches_are_within_the_radius_inclusive_on_utm_coordinates():
    db = np.array([[405156.0, 5025041.0], [405161.0, 5025041.0], [405161.01, 5025041.0], [405100.0, 5025100.0]])
    q = np.array([[405156.0, 5025041.0], [405300.0, 5025300.0]])
    found = true_matches(db, q, 5.0)
    assert found[0].tolist() == [0, 1] and found[1].tolist() == []
