import numpy as np
import pytest

from vinebench.errors import VinebenchError
from vinebench.eval import ranking
from vinebench.eval.ranking import rank, top_k


def brute(scores: np.ndarray, k: int) -> np.ndarray:
    return np.array([sorted(range(scores.shape[1]), key=lambda j: (-row[j], j))[:k] for row in scores])


def test_top_k_breaks_ties_by_lower_index_exactly():
    rng = np.random.default_rng(1)
    for _ in range(300):
        n, m, k = rng.integers(1, 30), rng.integers(1, 50), rng.integers(1, 30)
        s = rng.integers(0, 4, (n, m)).astype(np.float32)
        assert (top_k(s, min(k, m)) == brute(s, min(k, m))).all()


@pytest.mark.parametrize("similarity", ["euclidean", "cosine"])
def test_rank_equals_brute_force_and_is_chunked(similarity, monkeypatch):
    rng = np.random.default_rng(2)
    db = rng.standard_normal((300, 8)).astype(np.float32)
    q = rng.standard_normal((70, 8)).astype(np.float32)
    if similarity == "euclidean":
        scores = -((q[:, None, :].astype(np.float64) - db[None]) ** 2).sum(-1)
    else:
        scores = (q / np.linalg.norm(q, axis=1, keepdims=True)) @ (db / np.linalg.norm(db, axis=1, keepdims=True)).T
    expect = brute(scores, 25)
    monkeypatch.setattr(ranking, "_CHUNK_BYTES", 4 * 300 * 16)  # 16 queries per chunk
    seen = []
    got = rank(db, q, similarity, 25, progress=seen.append)
    assert (got == expect).all()
    assert sum(seen) == 70 and len(seen) == 5


def test_rank_with_fewer_database_items_than_k_returns_all_of_them():
    db = np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 0.0]], np.float32)
    got = rank(db, np.array([[0.9, 0.0]], np.float32), "euclidean", 25)
    assert got.tolist() == [[2, 0, 1]]


def test_zero_descriptor_has_cosine_zero_with_everything():
    db = np.array([[1.0, 0.0], [0.0, 0.0], [-1.0, 0.0]], np.float32)
    assert rank(db, np.array([[1.0, 0.0]], np.float32), "cosine", 3).tolist() == [[0, 1, 2]]


def test_bad_descriptors_are_refused():
    with pytest.raises(VinebenchError, match="NaN"):
        rank(np.array([[np.nan]], np.float32), np.array([[1.0]], np.float32), "cosine", 1)
    with pytest.raises(VinebenchError, match="shapes"):
        rank(np.zeros((2, 3), np.float32), np.zeros((2, 4), np.float32), "cosine", 1)
    with pytest.raises(VinebenchError, match="similarity"):
        rank(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32), "manhattan", 1)


def float64_ranking(db: np.ndarray, q: np.ndarray, similarity: str, k: int) -> np.ndarray:
    db, q = db.astype(np.float64), q.astype(np.float64)
    if similarity == "cosine":
        db = db / np.linalg.norm(db, axis=1, keepdims=True)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        scores = q @ db.T
    else:
        scores = -((q[:, None, :] - db[None]) ** 2).sum(-1)
    return np.argsort(-scores, axis=1, kind="stable")[:, :k]


@pytest.mark.parametrize("similarity", ["euclidean", "cosine"])
def test_rank_is_exact_for_descriptors_with_a_large_common_component(similarity):
    # Non-normalised embeddings (GeM outputs are positive) share a large common part; float32
    # scores of the raw vectors lose their neighbours to cancellation.
    rng = np.random.default_rng(3)
    db = (10.0 + 0.05 * rng.standard_normal((2000, 256))).astype(np.float32)
    q = (10.0 + 0.05 * rng.standard_normal((300, 256))).astype(np.float32)
    expect = float64_ranking(db, q, similarity, 25)
    assert (rank(db, q, similarity, 25) == expect).all()


def test_rank_scores_on_one_blas_thread_whatever_the_process_uses(monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    seen = []
    plain = ranking._scores

    def scores(*args):
        seen.append({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        return plain(*args)

    monkeypatch.setattr(ranking, "_scores", scores)
    rng = np.random.default_rng(0)
    db, q = rng.standard_normal((300, 16)), rng.standard_normal((40, 16))
    with threadpool_limits(2, user_api="blas"):
        got = rank(db, q, "euclidean", 5)
        after = {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}
    assert seen == [{1}] and after == {2}  # one thread inside, the caller's setting restored
    d = ((q[:, None, :] - db[None, :, :]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(got, np.argsort(d, axis=1, kind="stable")[:, :5])
