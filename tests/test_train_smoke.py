"""Training learns, on the tiny twins with the smoke recipe:

- on BLT (blt_zones: an Ouster scan every 8 m along the same five inter-rows in eleven campaigns),
  Recall@1 over the protocol's pairs rises clearly above the untrained network's;
- on TEMPO-VINE (tempo_livox_zones), whose tiny twin keeps a Livox scan only every 25 m (its 580
  training scans hold about 50 places, too few to teach retrieval in a smoke budget), the Truncated
  Smooth AP loss of scans it never trained on (the test zones' scans, batched by the pair sampler,
  without augmentation) falls clearly below the untrained network's.

The slow tests train the cpu recipe on default twins, where Recall@1 rises clearly too (docs/measurements.md
gives the numbers): MinkUNeXt-VINE on TEMPO-VINE, and PointNetVLAD and LPD-Net on BLT: the point
networks learn too slowly for a smoke budget (about two points of Recall@1 on the tiny BLT twin).
The recall is computed on the zone protocol's pairs among every fifth run, to keep the embedding
short.
"""

from __future__ import annotations

import numpy as np
import pytest

import torch

from vinebench.eval.groundtruth import true_matches
from vinebench.eval.metrics import needed_k, pair_metrics, summarise
from vinebench.eval.ranking import rank
from vinebench.protocols.base import Split
from vinebench.registry import protocol
from vinebench.embedding import store_rows
from vinebench.train.cells import plan_for, trainable_method
from vinebench.methods.training import LossOptions
from vinebench.train.modelstore import ModelStore
from vinebench.train.sampler import PairBatchSampler, chunk_slices
from vinebench.train.trainer import train
from vinebench.train.tuples import training_set

pytestmark = [pytest.mark.usefixtures("torch_one_thread"), pytest.mark.integration]


def twin_split(preset: str, cache, dataset: str = "tempo-vine", name: str = "tempo_livox_zones"):
    from vinebench.synth import default_store

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VINEBENCH_CACHE", str(cache))
        store = default_store(dataset, preset)
    p = protocol(name)
    table = p.select(store.table)
    (split,) = p.splits(table)
    return store, table, split


@pytest.fixture(scope="module")
def tiny(tiny_twins_cache):
    return twin_split("tiny", tiny_twins_cache)


def untrained_and_trained(store, table, split, recipe: str, models, name: str = "minkunext_vine"):
    """(the untrained network, the network after `recipe`), both ready to embed."""
    plan = plan_for(name, recipe, "cpu")
    untrained = trainable_method(name, "cpu")
    untrained.initialise(plan.seed)
    untrained.allow_untrained = True
    method = trainable_method(name, "cpu")
    model = train(method, store, training_set(store, table, split), plan, models=ModelStore(models),
                  quiet=True, say=lambda s: None)
    method.load_weights(model.weights)
    return untrained, method


def recall_at_1(method, store, table, split, every: int = 5) -> tuple[float, int]:
    """Recall@1 over the split's pairs whose database and query runs are among every `every`-th
    run; also the number of evaluated queries."""
    runs = set(sorted({p.label.split(" <- ")[0] for p in split.pairs})[::every])
    pairs = [p for p in split.pairs if set(p.label.split(" <- ")) <= runs]
    rows = np.unique(np.concatenate([np.r_[p.database, p.queries] for p in pairs]))
    where = store_rows(store, table["scan_id"].to_numpy()[rows])
    desc = method.embed([store.cloud(int(r)) for r in where])
    at = {int(r): i for i, r in enumerate(rows)}
    xy = table[["easting", "northing"]].to_numpy()
    metrics = []
    for p in pairs:
        db = desc[[at[int(r)] for r in p.database]]
        q = desc[[at[int(r)] for r in p.queries]]
        ranked = rank(db, q, method.meta.similarity, needed_k(len(p.database)))
        matches = true_matches(xy[p.database], xy[p.queries], split.positive_radius)
        metrics.append(pair_metrics(p.label, ranked, matches, len(p.database)))
    s = summarise(metrics)
    return s.recall_at[0], s.queries_evaluated


@pytest.fixture(scope="module")
def tiny_blt(tiny_twins_cache):
    return twin_split("tiny", tiny_twins_cache, "blt", "blt_zones")


@pytest.fixture(scope="module")
def methods(tiny, tmp_path_factory):
    return untrained_and_trained(*tiny, "smoke", tmp_path_factory.mktemp("models"))


def held_out_loss(method, store, table, split, batches: int = 3) -> float:
    """Mean loss of the method on pair batches of 48 of the scans the split does not train on."""
    rows = np.setdiff1d(np.arange(len(table)), split.train)
    held = training_set(store, table, Split("held out", rows, split.pairs, split.positive_radius,
                                            split.tuple_radii))
    module = method.training_module().eval()
    loss_fn = method.training_loss(LossOptions())
    losses = []
    for batch in PairBatchSampler(held.positives, 48, seed=7).batches(0)[:batches]:
        pos, neg = held.masks(batch)
        clouds = [store.cloud(int(r)) for r in held.store_rows[batch]]
        with torch.no_grad():
            parts = [module(method.training_batch(clouds[s])) for s in chunk_slices(len(batch), 16)]
            out = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
            losses.append(float(loss_fn(out, torch.from_numpy(pos), torch.from_numpy(neg))))
    return float(np.mean(losses))


def test_smoke_training_lowers_the_loss_of_places_it_never_saw(tiny, methods):
    untrained, trained = methods
    before, after = held_out_loss(untrained, *tiny), held_out_loss(trained, *tiny)
    assert after <= before - 0.15, f"held-out loss {before:.3f} -> {after:.3f}"


def test_smoke_training_raises_recall_at_1_on_the_tiny_blt_twin(tiny_blt, tmp_path_factory):
    untrained, trained = untrained_and_trained(*tiny_blt, "smoke", tmp_path_factory.mktemp("models"))
    before, queries = recall_at_1(untrained, *tiny_blt, every=1)
    after, _ = recall_at_1(trained, *tiny_blt, every=1)
    assert queries > 2000
    assert after >= before + 3.0, f"Recall@1 {before:.1f} -> {after:.1f} over {queries} queries"


@pytest.mark.slow
@pytest.mark.parametrize("name, dataset, protocol_name", [
    ("minkunext_vine", "tempo-vine", "tempo_livox_zones"),
    ("pointnetvlad", "blt", "blt_zones"),
    ("lpdnet", "blt", "blt_zones"),
])
def test_cpu_training_raises_recall_at_1_on_a_default_twin(name, dataset, protocol_name,
                                                           tmp_path_factory):
    twin = twin_split("default", tmp_path_factory.mktemp("cache"), dataset, protocol_name)
    untrained, trained = untrained_and_trained(*twin, "cpu", tmp_path_factory.mktemp("models"), name)
    before, queries = recall_at_1(untrained, *twin)
    after, _ = recall_at_1(trained, *twin)
    assert queries > 2000
    assert after >= before + 5.0, f"Recall@1 {before:.1f} -> {after:.1f}"
