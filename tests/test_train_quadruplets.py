"""PointNetVLAD's training tuples (the quadruplet sampler), their loss, and the point networks
through the shared trainer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vinebench.data.store import DatasetStore
from vinebench.errors import VinebenchError
from vinebench.methods.quadruplet import lazy_quadruplet, quadruplet_loss
from vinebench.train.quadruplets import QuadrupletSampler
from vinebench.train.recipes import QuadrupletSettings, RecipeError, recipe
from vinebench.train.tuples import neighbours

from trainfixtures import line_store

pytestmark = pytest.mark.usefixtures("torch_one_thread")
SMALL = QuadrupletSettings(positives=2, negatives=4, hard=2, sampled=1000, mine_from=2)


def line(n: int = 120, step: float = 2.0):
    """Positions every `step` m on a line, with the TEMPO-VINE tuple radii."""
    xy = np.c_[step * np.arange(n), np.zeros(n)]
    return xy, neighbours(xy, 7.0, include_self=False), neighbours(xy, 15.0, include_self=True)


def sampler(settings=SMALL, tuples=3, seed=5, max_batches=None):
    xy, pos, non_neg = line()
    return xy, pos, non_neg, QuadrupletSampler(pos, non_neg, tuples * settings.size, seed, settings,
                                               max_batches)


def test_tuples_are_query_positives_negatives_and_another_negative():
    xy, pos, non_neg, s = sampler()
    batches = s.batches(0)
    assert len(batches) == len(s.queries) // 3
    seen = []
    for batch in batches:
        assert len(batch) == 3 * SMALL.size
        for t in batch.reshape(3, SMALL.size):
            q, p, n, o = t[0], t[1:3], t[3:7], t[7]
            seen.append(q)
            assert set(p) <= set(pos[q]) and len(set(p)) == 2
            assert not set(n) & set(non_neg[q]) and len(set(n)) == 4
            assert o not in non_neg[q] and o not in n
            assert all(o not in pos[j] for j in n)
    assert len(set(seen)) == len(seen)  # each query once an epoch
    again = s.batches(0)
    assert all(np.array_equal(a, b) for a, b in zip(batches, again))
    assert not all(np.array_equal(a, b) for a, b in zip(batches, s.batches(1, lambda i: xy[i])))


def test_hard_negatives_are_the_closest_in_descriptor_space_from_mine_from_on():
    xy, pos, non_neg, s = sampler(max_batches=2)
    calls = []

    def embed(items):
        calls.append(items)
        return xy[items]  # descriptor = position: the hardest negatives are the nearest ones

    s.next_epoch(embed)
    assert calls == []  # epoch 1 mines nothing
    batches = s.next_epoch(embed)
    assert len(calls) == 1 and np.array_equal(calls[0], np.arange(len(xy)))
    for t in np.concatenate(batches).reshape(-1, SMALL.size):
        q, n = t[0], t[3:7]
        beyond = np.setdiff1d(np.arange(len(xy)), non_neg[q])
        nearest = beyond[np.argsort(np.abs(xy[beyond, 0] - xy[q, 0]), kind="stable")[:2]]
        assert set(n[:2]) == set(nearest)


def test_a_mining_pool_holds_the_epochs_queries_and_is_seeded():
    pooled = QuadrupletSettings(positives=2, negatives=4, hard=2, sampled=50, mine_from=1, pool=20)
    xy, pos, non_neg, s = sampler(pooled, max_batches=2)
    queries = s.epoch_queries(0)
    items = s.mining_items(0, queries)
    assert set(np.concatenate(queries)) <= set(items) and len(items) <= 20 + 6
    assert np.array_equal(items, s.mining_items(0, queries))
    with pytest.raises(VinebenchError, match="mines hard negatives: it needs descriptors"):
        s.batches(0)


def test_sampler_state_continues_the_epochs_and_refuses_another_run():
    xy, pos, non_neg, s = sampler()
    s.next_epoch()
    state = s.state_dict()
    *_, t = sampler()
    t.load_state_dict(state)
    embed = lambda items: xy[items]  # noqa: E731
    assert all(np.array_equal(a, b) for a, b in zip(s.next_epoch(embed), t.next_epoch(embed)))
    *_, other = sampler(seed=6)
    with pytest.raises(VinebenchError, match="seed=5, this run 6"):
        other.load_state_dict(state)


def test_bad_tuple_settings_are_clear_errors():
    xy, pos, non_neg = line(12)
    with pytest.raises(VinebenchError, match="give a multiple of 8"):
        QuadrupletSampler(pos, non_neg, 12, 0, SMALL)
    with pytest.raises(VinebenchError, match="fewer than the 5 tuples of a batch"):
        QuadrupletSampler(pos[:4], non_neg[:4], 5 * SMALL.size, 0, SMALL)
    with pytest.raises(RecipeError, match="give a multiple of 22"):
        recipe("paper").plan("pointnetvlad").with_overrides(batch_size=40)
    with pytest.raises(RecipeError, match="hard negatives 5"):
        QuadrupletSettings(negatives=4, hard=5)


def test_the_loss_reads_whole_tuples_in_their_layout():
    torch.manual_seed(0)
    x = torch.randn(2 * SMALL.size, 5)
    loss = quadruplet_loss(SMALL.positives, SMALL.negatives)
    t = x.reshape(2, SMALL.size, 5)
    want = lazy_quadruplet(t[:, 0], t[:, 1:3], t[:, 3:7], t[:, 7])
    masks = torch.zeros(len(x), len(x), dtype=torch.bool)
    assert float(loss({"global": x}, masks, masks)) == pytest.approx(float(want), rel=1e-6)
    with pytest.raises(ValueError, match="not whole tuples of 8"):
        loss({"global": x[:-1]}, masks, masks)


@pytest.mark.parametrize("name, tuples, negatives", [
    ("pointnetvlad", 2, 18),  # train_pointnetvlad.py: batch_num_queries 2, negatives_per_query 18
    ("lpdnet", 1, 14),        # train_lpdnet.py: batch_num_queries 1, negatives_per_query 14
])
def test_paper_recipe_of_the_point_networks_is_their_codes(name, tuples, negatives):
    s = recipe("paper").plan(name).settings
    size = 2 + 2 + negatives
    assert (s.epochs, s.batch_size, s.chunk, s.lr, s.weight_decay, s.augment) == (
        20, tuples * size, tuples * size, 5e-5, 0.0, False)
    assert [round(s.schedule.lr(s.lr, e), 12) for e in (0, 4, 5, 10, 100)] == [
        5e-5, 5e-5, 4.5e-5, 4.05e-5, 1e-5]
    q = s.quadruplets
    assert (q.positives, q.negatives, q.hard, q.sampled, q.pool, q.size) == (
        2, negatives, 10, 4000, None, size)


def test_reduced_recipes_of_the_point_networks():
    for name in ("cpu", "smoke"):  # both networks on PointNetVLAD's tuples
        assert {recipe(name).plan(m).settings.quadruplets.negatives
                for m in ("pointnetvlad", "lpdnet")} == {18}
    assert recipe("cpu").plan("lpdnet").settings.chunk == 4  # LPD-Net's graphs: ~14 GB for 22
    assert recipe("cpu").plan("pointnetvlad").settings.chunk == 22
    assert recipe("paper").plan("minkunext_vine").settings.quadruplets is None
    assert "quadruplets" not in recipe("cpu").plan("minkunext_vine").to_json()["settings"]


def test_plain_batchnorm_statistics_follow_the_gradient_passes_only():
    from vinebench.train.multistage import multistage_step
    from vinebench.train.sampler import chunk_slices

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4))
    x = torch.randn(8, 3)
    plain = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4))
    plain.load_state_dict(net.state_dict())
    plain.train()(x)  # one forward pass of the whole batch
    module = _Outputs(net).train()
    mask = torch.zeros(8, 8, dtype=torch.bool)
    multistage_step(module, module, lambda j: x, chunk_slices(8, 8),
                    lambda out, p, n: out["global"].square().mean(), mask, mask)
    torch.testing.assert_close(net[1].running_mean, plain[1].running_mean)
    torch.testing.assert_close(net[1].running_var, plain[1].running_var)
    assert int(net[1].num_batches_tracked) == 1


class _Outputs(torch.nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return {"global": self.net(x)}


@pytest.mark.integration
@pytest.mark.parametrize("name", ["pointnetvlad", "lpdnet"])
def test_the_point_networks_train_through_the_shared_trainer(name, tmp_path):
    from vinebench.registry import resolve_method
    from vinebench.train.cells import distinct_training_sets, plan_for
    from vinebench.train.modelstore import ModelStore
    from vinebench.train.trainer import train
    from vinebench.registry import protocol

    store = DatasetStore.open(line_store(tmp_path / "store", n=150))
    (cells,) = distinct_training_sets(protocol("tempo_livox_zones"), store)
    entry = resolve_method(name).entry
    method = entry.factory(entry.config_for(None, device="cpu", points=128))
    before = {k: v.clone() for k, v in method.state_dict().items()}
    plan = plan_for(name, "smoke", "cpu", epochs=2)
    model = train(method, store, cells.data, plan, models=ModelStore(tmp_path / "m"), quiet=True,
                  say=lambda s: None)
    history = model.record["history"]
    assert [h["elements"] for h in history] == [3 * 44, 3 * 44]
    assert all(np.isfinite(h["loss"]) and h["loss"] > 0 for h in history)
    assert model.record["plan"]["settings"]["quadruplets"]["negatives"] == 18
    state = method.state_dict()
    assert any(not torch.equal(before[k], state[k]) for k in state)
    fresh = entry.factory(entry.config_for(None, device="cpu", points=128))
    fresh.load_weights(model.weights)
    assert all(torch.equal(v, state[k]) for k, v in fresh.state_dict().items())
    clouds = [store.cloud(i) for i in range(3)]
    assert fresh.embed(clouds).shape == (3, 256)
    with pytest.raises(VinebenchError, match="trains without augmentation"):
        method.training_batch(clouds, augment=[lambda p: p] * 3)
    with pytest.raises(VinebenchError, match="trains on quadruplet tuples"):
        method.training_loss(plan.settings.loss, None)
