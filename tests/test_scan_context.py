import math

import numpy as np
import pytest

from vinebench.errors import VinebenchError
from vinebench.methods.base import Method, MethodMeta, Reranking
from vinebench.methods.scan_context import ring_key, scan_context, shift_distances, voxel_downsample
from vinebench.registry import build_method

RING_M, SECTOR_DEG = 3.0, 6.0  # default 60 m / 20 rings, 360 / 60 sectors


def polar(r: float, deg: float, z: float) -> list[float]:
    return [r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg)), z]


def cloud(points: list[list[float]]) -> np.ndarray:
    return np.asarray(points, dtype=np.float32)


def cell_cloud(cells: list[tuple[int, int, float]], turn: int = 0) -> np.ndarray:
    """One point at the centre of each (ring, sector) cell with height z, turned by `turn` sectors."""
    return cloud([polar((ring + 0.5) * RING_M, (sector + turn + 0.5) * SECTOR_DEG, z)
                  for ring, sector, z in cells])


def random_cells(seed: int, n: int = 150) -> list[tuple[int, int, float]]:
    rng = np.random.default_rng(seed)
    flat = rng.choice(np.arange(2 * 60, 20 * 60), n, replace=False)  # rings >= 2: points > 0.4 m apart
    return [(int(f) // 60, int(f) % 60, float(z)) for f, z in zip(flat, rng.uniform(-1.5, 3.0, n))]


def brute_distance(a: np.ndarray, b: np.ndarray) -> float:
    rings, sectors = a.shape
    a, b = a.tolist(), b.tolist()
    best = math.inf
    for s in range(sectors):
        total, used = 0.0, 0
        for j in range(sectors):
            u = [a[r][j] for r in range(rings)]
            v = [b[r][(j + s) % sectors] for r in range(rings)]
            nu, nv = math.sqrt(sum(x * x for x in u)), math.sqrt(sum(x * x for x in v))
            if nu == 0 or nv == 0:
                continue
            total += 1 - sum(x * y for x, y in zip(u, v)) / (nu * nv)
            used += 1
        best = min(best, total / used if used else 1.0)
    return best


def test_points_land_in_their_bins_with_their_heights():
    sc = scan_context(cloud([
        polar(10.0, 100.0, 1.5),   # ring 3, sector 16: 1.5 + 2
        polar(10.5, 101.0, 0.5),   # same bin, lower
        polar(59.9, 359.0, 0.25),  # last ring, last sector
        polar(20.0, 200.0, -3.0),  # ring 6, sector 33: clamps to 0
        [0.0, 60.0, 5.0],          # exactly at max range: dropped
        polar(75.0, 45.0, 5.0),    # beyond: dropped
    ]))
    assert sc.shape == (20, 60)
    assert sc[3, 16] == pytest.approx(3.5, abs=1e-6)
    assert sc[19, 59] == pytest.approx(2.25, abs=1e-6)
    assert sc[6, 33] == 0.0
    assert np.count_nonzero(sc) == 2


def test_boundaries_go_to_the_outer_ring_and_the_counter_clockwise_sector():
    sc = scan_context(cloud([[3.0, 0.0, 1.0], [0.0, 9.0, 2.0], [-6.0, 0.0, 3.0], [0.0, -12.0, 4.0]]))
    assert sc[1, 0] == 3.0 and sc[3, 15] == 4.0 and sc[2, 30] == 5.0 and sc[4, 45] == 6.0
    assert np.count_nonzero(sc) == 4


def test_empty_and_far_clouds_give_zeros():
    assert not scan_context(np.zeros((0, 4), np.float32)).any()
    assert not scan_context(cloud([polar(61.0, 10.0, 3.0)])).any()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_cloud_with_nan_or_infinite_points_is_refused_clearly(bad):
    points = cloud([polar(5.0, 10.0, 1.0), polar(7.0, 40.0, 1.0), polar(9.0, 80.0, 1.0)])
    points[1, 0] = bad
    with pytest.raises(VinebenchError, match="1 of the cloud's 3 points have a NaN or infinite"):
        scan_context(points)
    with pytest.raises(VinebenchError, match=r"\(N, 3\+\) cloud"):
        scan_context(np.zeros(5, np.float32))


def test_cell_keeps_only_the_first_500_points():
    low = [polar(31.0, 2.0, 0.0)] * 500  # ring 10, sector 0, height 2
    high = [polar(31.5, 3.0, 5.0)]       # same cell, height 7
    assert scan_context(cloud(low + high), voxel=0)[10, 0] == pytest.approx(2.0)
    assert scan_context(cloud(high + low), voxel=0)[10, 0] == pytest.approx(7.0)
    assert scan_context(cloud(low + high), voxel=0, max_points_per_cell=501)[10, 0] == 7.0
    # Downsampled, the 500 copies are one point, so the cap is not reached.
    assert scan_context(cloud(low + high))[10, 0] == pytest.approx(7.0)


def test_voxel_downsample_averages_each_voxel():
    points = np.array([[0.0, 0.0, 0.0, 1.0], [0.04, 0.02, 0.0, 3.0],
                       [0.2, 0.0, 0.0, 5.0], [0.26, 0.0, 0.3, 7.0]])
    # Grid anchored at min - voxel / 2 = -0.05: x voxels 0, 0, 2, 3; z voxels 0, 0, 0, 3.
    expected = [[0.02, 0.01, 0.0, 2.0], [0.2, 0.0, 0.0, 5.0], [0.26, 0.0, 0.3, 7.0]]
    np.testing.assert_allclose(voxel_downsample(points, 0.1), expected, atol=1e-12)
    assert voxel_downsample(points, 0).shape == (4, 4)


def test_voxel_downsample_matches_open3d():
    o3d = pytest.importorskip("open3d")
    points = np.random.default_rng(3).uniform(-4, 4, (4000, 3))
    theirs = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
                        .voxel_down_sample(0.5).points)
    ours = voxel_downsample(points, 0.5)
    assert len(ours) == len(theirs) < len(points)
    by_xyz = lambda p: p[np.lexsort(p.T[::-1])]  # noqa: E731
    np.testing.assert_allclose(by_xyz(ours), by_xyz(theirs), rtol=0, atol=1e-12)


def test_ring_keys():
    m = np.array([[0.0, 2.0, 4.0, 0.0], [1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(ring_key(m), [1.5, 1.0, 0.0])
    np.testing.assert_allclose(ring_key(m, "occupancy"), [0.5, 1.0, 0.0])
    with pytest.raises(VinebenchError):
        ring_key(m, "median")
    c = cell_cloud(random_cells(0))
    for kind in ("mean", "occupancy"):
        d = build_method("scan_context+shift", ring_key=kind).embed([c])[0]
        np.testing.assert_allclose(d[:20], ring_key(d[20:].reshape(20, 60), kind), rtol=1e-6)


def test_shift_distance_is_zero_against_a_turned_copy():
    cells = random_cells(1)
    sc = scan_context(cell_cloud(cells))
    turned = scan_context(cell_cloud(cells, turn=17))
    np.testing.assert_allclose(turned, np.roll(sc, 17, axis=1), atol=1e-5)
    assert shift_distances(sc, turned[None])[0] == pytest.approx(0.0, abs=1e-9)
    assert shift_distances(sc, sc[None])[0] == pytest.approx(0.0, abs=1e-9)


def test_shift_variant_ranks_the_turned_copy_first():
    cells = random_cells(2)
    method = build_method("scan_context+shift")
    db_clouds = [cell_cloud(random_cells(5)), cell_cloud(cells, turn=23), cell_cloud(random_cells(6))]
    db, query = method.embed(db_clouds), method.embed([cell_cloud(cells)])
    assert method.rank(db, query, 3)[0, 0] == 1
    # Plain cosine of the flattened grid does not see through the turn.
    flat_db, flat_q = build_method("scan_context").embed(db_clouds), build_method("scan_context").embed([cell_cloud(cells)])[0]
    cos = (flat_db @ flat_q) / np.linalg.norm(flat_db, axis=1) / np.linalg.norm(flat_q)
    assert cos[1] < 0.5


def test_shift_distance_matches_the_definition():
    rng = np.random.default_rng(4)
    sparse = lambda *shape: rng.uniform(0, 3, shape) * (rng.random(shape) < 0.4)  # noqa: E731
    query, cands = sparse(3, 7), sparse(12, 3, 7)
    cands[0] = 0.0                          # all empty: no shared column
    cands[1, :, :] = 0.0
    cands[1, :, 0] = 1.0
    query[:, 3] = 0.0
    expected = [brute_distance(query, c) for c in cands]
    assert expected[0] == 1.0
    np.testing.assert_allclose(shift_distances(query, cands), expected, rtol=0, atol=1e-12)


def test_rank_orders_by_shift_distance_with_ties_by_index():
    rng = np.random.default_rng(5)
    rings, sectors = 3, 7
    method = build_method("scan_context+shift", rings=rings, sectors=sectors)
    mats = rng.uniform(0, 3, (9, rings, sectors)) * (rng.random((9, rings, sectors)) < 0.6)
    mats[6] = mats[2]  # a tie: the lower index comes first
    desc = np.concatenate([mats.mean(axis=2), mats.reshape(9, -1)], axis=1).astype(np.float32)
    db, queries = desc[:8], desc[[8, 2]]
    got = method.rank(db, queries, 5)
    assert got.shape == (2, 5) and got.dtype == np.int64
    for q, row in zip(queries, got):
        qm = q[rings:].reshape(rings, sectors).astype(np.float64)
        dist = [brute_distance(qm, d[rings:].reshape(rings, sectors).astype(np.float64)) for d in db]
        expected = sorted(range(len(db)), key=lambda i: (round(dist[i], 9), i))[:5]
        assert row.tolist() == expected
    assert got[1, :2].tolist() == [2, 6]
    # Few candidates: the k asked for still come back, from the ring-key neighbours.
    few = build_method("scan_context+shift", rings=rings, sectors=sectors, candidates=2)
    assert few.rank(db, queries, 4).shape == (2, 4)
    assert method.rank(db, queries, 50).shape == (2, 8)
    assert method.rank(db, queries[:0], 5).shape == (0, 5)
    with pytest.raises(VinebenchError):
        method.rank(db[:, :-1], queries, 5)


def test_dims_dtype_determinism_and_progress():
    clouds = [cell_cloud(random_cells(s)) for s in range(3)]
    clouds.append(np.random.default_rng(9).uniform(-70, 70, (2000, 4)).astype(np.float32))
    calls: list[int] = []
    for variant, dim in ((None, 1200), ("shift", 1220)):
        method = build_method(f"scan_context+{variant}" if variant else "scan_context")
        assert isinstance(method, Method) and isinstance(method.meta, MethodMeta)
        assert isinstance(method, Reranking) == (variant == "shift")
        assert method.meta.dim == dim
        out = method.embed(clouds, progress=calls.append)
        assert out.shape == (4, dim) and out.dtype == np.float32
        np.testing.assert_array_equal(out, method.embed(clouds))
        assert (out >= 0).all() and out[:, -1200:].any(axis=1).all()
    assert calls == [1] * 8
    assert build_method("scan_context").meta.dim == 1200
    assert build_method("scan_context", rings=10, sectors=30).meta.dim == 300
    assert build_method("scan_context+shift", rings=10, sectors=30).meta.dim == 310
    assert build_method("scan_context").embed([]).shape == (0, 1200)
