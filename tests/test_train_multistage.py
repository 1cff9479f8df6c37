"""Multistage backprop against plain backprop, and the BatchNorm statistics it records."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from vinebench.methods.minkowski_nets import DescriptorOutputs, MinkLoc3Dv2
from vinebench.nn import SparseTensor, batchstats
from vinebench.methods.losses import truncated_smooth_ap
from vinebench.train.multistage import batchnorm_layers, multistage_step
from vinebench.train.sampler import chunk_slices

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def voxel_clouds(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.unique(rng.integers(-12, 12, (300, 3)), axis=0) for _ in range(n)]


def setup(n: int = 6, chunk: int = 2):
    torch.manual_seed(0)
    module = DescriptorOutputs(MinkLoc3Dv2(), ("global",)).double().train()
    clouds = voxel_clouds(n)
    slices = chunk_slices(n, chunk)

    def make_input(j: int) -> SparseTensor:
        return SparseTensor.from_voxels(clouds[slices[j]], dtype=torch.float64)

    pos = torch.zeros(n, n, dtype=torch.bool)
    for a in range(0, n, 2):
        pos[a, a + 1] = pos[a + 1, a] = True
    neg = ~pos & ~torch.eye(n, dtype=torch.bool)

    def loss_fn(out, p, q):
        return truncated_smooth_ap(out["global"], p, q, tau=0.1)

    return module, make_input, slices, loss_fn, pos, neg


def test_multistage_gives_the_gradients_of_plain_backprop():
    module, make_input, slices, loss_fn, pos, neg = setup()
    plain = copy.deepcopy(module)
    loss = multistage_step(module, module, make_input, slices, loss_fn, pos, neg)
    # plain: the same chunks (so the same BatchNorm batches), one graph for the whole batch
    out = torch.cat([plain(make_input(j))["global"] for j in range(len(slices))])
    want = loss_fn({"global": out}, pos, neg)
    want.backward()
    assert loss == pytest.approx(want.item(), rel=1e-12)
    grads = {n: p.grad for n, p in module.named_parameters()}
    compared = 0
    for name, p in plain.named_parameters():
        if p.grad is None:
            assert grads[name] is None or not grads[name].any()
            continue
        torch.testing.assert_close(grads[name], p.grad, rtol=1e-9, atol=1e-12)
        compared += 1
    assert compared > 10


def test_recorded_batch_statistics_equal_batchnorm_updates_in_order():
    module, make_input, slices, loss_fn, pos, neg = setup()
    plain = copy.deepcopy(module)
    multistage_step(module, module, make_input, slices, loss_fn, pos, neg)
    # What BatchNorm itself does when every pass updates it: stage 1, then stage 3, chunk order.
    with torch.no_grad():
        for j in range(len(slices)):
            plain(make_input(j))
    for j in range(len(slices)):
        plain(make_input(j))
    for a, b in zip(batchnorm_layers(module), batchnorm_layers(plain)):
        torch.testing.assert_close(a.bn.running_mean, b.bn.running_mean, rtol=1e-10, atol=1e-12)
        torch.testing.assert_close(a.bn.running_var, b.bn.running_var, rtol=1e-10, atol=1e-12)
        assert int(a.bn.num_batches_tracked) == int(b.bn.num_batches_tracked) == 2 * len(slices)


def test_recording_leaves_the_running_statistics_alone_until_applied():
    module, make_input, *_ = setup()
    layer = batchnorm_layers(module)[0]
    before = layer.bn.running_mean.clone()
    with batchstats.recording() as log:
        module(make_input(0))
    assert torch.equal(layer.bn.running_mean, before) and len(log) == len(batchnorm_layers(module))
    packed = batchstats.pack(log, batchnorm_layers(module))
    batchstats.apply_packed(packed, batchnorm_layers(module))
    assert not torch.equal(layer.bn.running_mean, before)
    module.eval()
    with batchstats.recording() as log:
        module(make_input(0))
    assert log == []  # evaluation mode uses and keeps the running statistics
