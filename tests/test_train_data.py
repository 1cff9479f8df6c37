"""Training tuples, the pair batch sampler and its sharding, and the training augmentation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vinebench.data.store import DatasetStore
from vinebench.errors import VinebenchError
from vinebench.protocols.base import EvalPair, Split
from vinebench.train.augment import (BLOCK_SCALE, JITTER_CLIP, ROTATION_DEG, BatchTransform,
                                     CloudAugmentation, batch_augmentations)
from vinebench.train.sampler import PairBatchSampler, chunk_slices, shard
from vinebench.train.tuples import NoPositivesError, neighbours, training_set

from conftest import make_store


def split_of(train_rows, radii=(7.0, 15.0)) -> Split:
    rows = np.asarray(train_rows)
    return Split("cell", rows, (EvalPair("p", rows[:1], rows[1:2]),), 5.0, radii)


@pytest.fixture
def line_store(tmp_path):
    """Two runs along a line, scans every 3 m; run2 is shifted 1 m east."""
    xy = np.c_[405000.0 + 3.0 * np.arange(12), np.full(12, 5025000.0)]
    root = make_store(tmp_path / "line", {("2024-02-15", "run1"): xy,
                                          ("2024-02-15", "run2"): xy + [1.0, 0.0]})
    return DatasetStore.open(root)


def test_positives_and_non_negatives_by_radius(line_store):
    table = line_store.table
    data = training_set(line_store, table, split_of(np.arange(len(table))))
    xy = table[["easting", "northing"]].to_numpy()
    for i in range(len(table)):
        d = np.hypot(*(xy - xy[i]).T)
        assert list(data.positives[i]) == [j for j in range(len(d)) if d[j] < 7.0 and j != i]
        assert list(data.non_negatives[i]) == [j for j in range(len(d)) if d[j] < 15.0]
    # strictly closer: a scan exactly 6 m away (same run, two steps) is a positive, 9 m is not
    assert neighbours(np.array([[0.0, 0.0], [7.0, 0.0], [6.9, 0.0]]), 7.0, False)[0].tolist() == [2]
    assert data.store_rows.tolist() == list(range(len(table)))  # the table is the store's own


def test_masks_of_a_batch_follow_the_tuples(line_store):
    data = training_set(line_store, line_store.table, split_of(np.arange(24)))
    items = np.array([0, 1, 5, 0, 11])  # item 0 repeats
    pos, neg = data.masks(items)
    for r, a in enumerate(items):
        for c, b in enumerate(items):
            if a == b:
                assert not pos[r, c] and not neg[r, c]
            else:
                assert pos[r, c] == (b in data.positives[a])
                assert neg[r, c] == (b not in data.non_negatives[a])
    assert not pos.diagonal().any() and not neg.diagonal().any()


def test_split_hash_follows_the_scans_content_and_positions(line_store):
    table = line_store.table
    base = training_set(line_store, table, split_of(np.arange(20)))
    assert base.hash() == training_set(line_store, table, split_of(np.arange(20))).hash()
    assert training_set(line_store, table, split_of(np.arange(19))).hash() != base.hash()
    moved = table.copy()
    moved.loc[3, "easting"] += 0.5
    assert training_set(line_store, moved, split_of(np.arange(20))).hash() != base.hash()
    changed = table.copy()
    changed.loc[3, "sha"] = "0" * 32
    assert training_set(line_store, changed, split_of(np.arange(20))).hash() != base.hash()
    other = training_set(line_store, table, split_of(np.arange(20), radii=(5.0, 12.0)))
    assert other.hash() != base.hash()


def test_a_split_without_positive_pairs_is_a_one_line_error(line_store):
    with pytest.raises(NoPositivesError, match="none of its 3 training scans") as info:
        training_set(line_store, line_store.table, split_of([0, 4, 8], radii=(2.0, 4.0)))
    assert "\n" not in str(info.value) and isinstance(info.value, VinebenchError)


def ring_positives(n: int) -> list[np.ndarray]:
    """Items on a ring: each has its two neighbours on either side as positives; item 0 none."""
    out = [np.array(sorted({(i + d) % n for d in (-2, -1, 1, 2)} - {0}), dtype=np.int64)
           for i in range(n)]
    out[0] = np.zeros(0, dtype=np.int64)
    for p in out:
        p.sort()
    return out


def test_sampler_batches_are_seeded_pairs_of_positives():
    positives = ring_positives(41)
    a = PairBatchSampler(positives, 8, seed=7)
    b = PairBatchSampler(positives, 8, seed=7)
    epoch0 = a.batches(0)
    assert [x.tolist() for x in epoch0] == [x.tolist() for x in b.batches(0)]
    assert [x.tolist() for x in a.batches(1)] != [x.tolist() for x in epoch0]
    assert [x.tolist() for x in PairBatchSampler(positives, 8, seed=8).batches(0)] != \
        [x.tolist() for x in epoch0]
    anchors = []
    for batch in epoch0:
        assert len(batch) % 2 == 0 and 4 <= len(batch) <= 8
        for anchor, second in batch.reshape(-1, 2):
            assert second in positives[anchor]
            anchors.append(int(anchor))
    assert 0 not in anchors and len(set(anchors)) == len(anchors)  # each anchor once
    assert all(len(x) == 8 for x in epoch0[:-1])
    assert len(PairBatchSampler(positives, 8, seed=7, max_batches=2).batches(0)) == 2


def test_sampler_state_continues_the_epochs():
    positives = ring_positives(30)
    full = PairBatchSampler(positives, 6, seed=1)
    first = [full.next_epoch() for _ in range(3)]
    resumed = PairBatchSampler(positives, 6, seed=1)
    part = PairBatchSampler(positives, 6, seed=1)
    part.next_epoch()
    resumed.load_state_dict(part.state_dict())
    assert [b.tolist() for b in resumed.next_epoch()] == [b.tolist() for b in first[1]]
    with pytest.raises(VinebenchError, match="batch_size"):
        PairBatchSampler(positives, 8, seed=1).load_state_dict(part.state_dict())
    with pytest.raises(VinebenchError, match="even batch size"):
        PairBatchSampler(positives, 7, seed=1)


def test_chunks_are_sharded_across_ranks_exactly_once():
    slices = chunk_slices(70, 16)
    assert [(s.start, s.stop) for s in slices] == [(0, 16), (16, 32), (32, 48), (48, 64), (64, 70)]
    for world in (1, 2, 3, 8):
        owned = [j for r in range(world) for j in shard(len(slices), r, world)]
        assert sorted(owned) == list(range(len(slices)))
    assert shard(5, 1, 2) == [1, 3] and shard(5, 0, 2) == [0, 2, 4] and shard(1, 1, 2) == []


def cloud(n: int = 4000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.5, 0.5, (n, 3)) * [1.0, 1.0, 0.05]


def test_cloud_augmentation_stays_in_its_ranges():
    xyz = cloud()
    none = BatchTransform(0.0, -1)
    removed, shifts = [], []
    for seed in range(60):
        out = CloudAugmentation(np.random.default_rng(seed), none)(xyz)
        assert out.shape[1] == 3
        removed.append(1 - len(out) / len(xyz))
        shifts.append(out.mean(axis=0) - xyz.mean(axis=0))
    removed = np.array(removed)
    # up to 10 % of the points at random, plus a block of up to a third of the footprint (p 0.4)
    assert removed.min() >= 0.0 and removed.max() <= 0.1 + BLOCK_SCALE[1] + 0.03
    assert 0.4 <= (removed <= 0.1 + 1e-9).mean() <= 0.8
    # the shift of the centroid is the 0.01 * N(0, 1) translation (plus what the block takes)
    assert np.abs(np.array(shifts)).max() < 0.2


def test_jitter_and_translation_by_hand():
    xyz = cloud(500)
    rng_seed = 5
    out = CloudAugmentation(np.random.default_rng(rng_seed), BatchTransform(0.0, -1))(xyz)
    rng = np.random.default_rng(rng_seed)
    jitter = np.clip(rng.normal(0.0, 0.001, xyz.shape), -JITTER_CLIP, JITTER_CLIP)
    n_remove = int(len(xyz) * rng.uniform(0.0, 0.1))
    drop = rng.choice(len(xyz), size=n_remove, replace=False) if n_remove else []
    want = np.delete(xyz + jitter, drop, axis=0) + 0.01 * rng.standard_normal((1, 3))
    if rng.random() >= 0.4:  # no block erase on this draw
        np.testing.assert_allclose(out, want)
    else:
        assert len(out) < len(want)


def test_batch_transform_rotates_within_five_degrees_and_flips_x_or_y():
    angles, flips = [], []
    for step in range(400):
        t = BatchTransform.draw(np.random.default_rng([0, step]))
        angles.append(t.angle)
        flips.append(t.flip)
    assert max(abs(a) for a in angles) <= math.radians(ROTATION_DEG)
    flips = np.array(flips)
    assert 0.18 < (flips == 0).mean() < 0.32 and 0.18 < (flips == 1).mean() < 0.32
    p = np.array([[1.0, 0.0, 0.5]])
    turned = BatchTransform(math.radians(4.0), -1)(p)
    assert np.hypot(*turned[0, :2]) == pytest.approx(1.0) and turned[0, 2] == 0.5
    assert abs(math.degrees(math.atan2(turned[0, 1], turned[0, 0]))) == pytest.approx(4.0)
    assert BatchTransform(0.0, 0)(p).tolist() == [[-1.0, 0.0, 0.5]]
    assert BatchTransform(0.0, 1)(np.array([[0.0, 2.0, 0.0]])).tolist() == [[0.0, -2.0, 0.0]]


def test_augmentations_depend_on_seed_epoch_step_and_position_only():
    xyz = cloud(300)
    a = [f(xyz) for f in batch_augmentations(1, 2, 3, range(4))]
    b = [f(xyz) for f in batch_augmentations(1, 2, 3, [2, 3])]  # another rank's share
    np.testing.assert_array_equal(a[2], b[0])
    np.testing.assert_array_equal(a[3], b[1])
    c = batch_augmentations(1, 2, 4, range(1))[0](xyz)
    assert not np.array_equal(a[0], c)
    assert batch_augmentations(1, 2, 3, [0])[0].batch == batch_augmentations(1, 2, 3, [9])[0].batch
