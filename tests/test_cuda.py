"""The engine and the networks on a CUDA GPU give what they give on the CPU.

Skipped where torch sees no CUDA GPU (`scripts/gpu_check` runs them on a GPU machine).
VINEBENCH_TEST_DEVICE=cpu runs them with the CPU standing in for the GPU, which exercises the tests
themselves on a machine without one.
"""

from __future__ import annotations

import itertools
import os

import numpy as np
import pytest
import torch

from vinebench.nn import Convolution, ConvolutionTranspose, SparseTensor
from vinebench.nn.coords import CoordinateManager

DEVICE = os.environ.get("VINEBENCH_TEST_DEVICE", "cuda")

pytestmark = [
    pytest.mark.skipif(DEVICE.startswith("cuda") and not torch.cuda.is_available(),
                       reason="torch sees no CUDA GPU"),
    pytest.mark.usefixtures("torch_one_thread"),
]


def voxels(n: int, batch: int, span: int, seed: int) -> torch.Tensor:
    """Unique (batch, x, y, z) voxels in [-span, span) with several batch items."""
    g = torch.Generator().manual_seed(seed)
    c = torch.cat([torch.randint(0, batch, (n, 1), generator=g),
                   torch.randint(-span, span, (n, 3), generator=g)], 1)
    return torch.unique(c, dim=0)


def pairs_by_offset(kmap) -> dict[int, set[tuple[int, int]]]:
    out: dict[int, set[tuple[int, int]]] = {}
    i, o = kmap.in_index.cpu().tolist(), kmap.out_index.cpu().tolist()
    for k, s, e in kmap.segments:
        out[k] = set(zip(i[s:e], o[s:e]))
    if kmap.identity is not None:
        out[kmap.identity] = {(r, r) for r in range(kmap.n_in)}
    return out


@pytest.mark.parametrize("span", [6, 40])  # dense and sparse
def test_kernel_maps_on_the_device_equal_the_cpu_maps(span):
    coords = voxels(3000, 3, span, seed=span)
    cpu, dev = CoordinateManager(coords), CoordinateManager(coords.to(DEVICE))
    for in_s, out_s, k in [(1, 1, 5), (1, 1, 3), (1, 2, 2), (2, 2, 3), (2, 4, 3), (4, 4, 3)]:
        a, b = cpu.kernel_map(in_s, out_s, k), dev.kernel_map(in_s, out_s, k)
        assert b.in_index.device.type == torch.device(DEVICE).type
        assert (a.n_in, a.n_out, a.identity) == (b.n_in, b.n_out, b.identity)
        assert pairs_by_offset(a) == pairs_by_offset(b), (in_s, out_s, k)
        assert torch.equal(cpu.coordinate_set(out_s).coordinates,
                           dev.coordinate_set(out_s).coordinates.cpu())


@pytest.mark.parametrize("k,stride", list(itertools.product([1, 2, 3, 5], [1, 2])))
def test_convolutions_and_gradients_on_the_device_equal_the_cpu(k, stride):
    coords = voxels(2500, 2, 10, seed=10 * k + stride)
    torch.manual_seed(k)
    feats = torch.randn(len(coords), 6)
    conv = Convolution(6, 7, kernel_size=k, stride=stride)
    tconv = ConvolutionTranspose(7, 5, kernel_size=k, stride=stride)
    results = {}
    for device in ("cpu", DEVICE):
        c, t = conv.to(device), tconv.to(device)
        leaf = feats.to(device).requires_grad_()
        x = SparseTensor.from_coordinates(coords.to(device), leaf)
        y = t(c(x))                    # down (or across) and back onto the input voxels
        assert y.same_voxels(x)
        (y.features ** 2).sum().backward()
        results[device] = (y.features.detach().cpu(), leaf.grad.cpu(),
                           c.kernel.grad.cpu(), t.kernel.grad.cpu())
        c.zero_grad()
        t.zero_grad()
    for want, got in zip(results["cpu"], results[DEVICE]):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("name", ["minkunext", "minkunext_vine", "minkloc3dv2"])
def test_networks_embed_alike_on_the_device_and_the_cpu(name):
    from vinebench.methods import minkowski

    rng = np.random.default_rng(0)
    clouds = []
    for n in (3000, 1200):
        r, a = rng.uniform(2, 40, n), rng.uniform(0, 2 * np.pi, n)
        clouds.append(np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(-1.5, 2.5, n),
                            rng.uniform(0, 1, n)].astype(np.float32))
    cpu = minkowski.build(name, device="cpu", allow_untrained=True)
    dev = minkowski.build(name, device=DEVICE, allow_untrained=True)
    dev.load_state_dict(cpu.state_dict())
    want, got = cpu.embed(clouds), dev.embed(clouds)
    assert got.shape == want.shape == (2, cpu.meta.dim)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize("name", ["pointnetvlad", "lpdnet"])
def test_point_networks_embed_alike_on_the_device_and_the_cpu(name):
    from vinebench.bench.embed import random_scans
    from vinebench.methods.learned import build_for_benchmark

    clouds = random_scans(3, 5000, seed=1)
    cpu = build_for_benchmark(name, device="cpu", points=1024)
    dev = build_for_benchmark(name, device=DEVICE, points=1024)
    dev.load_state_dict(cpu.state_dict())
    want, got = cpu.embed(clouds), dev.embed(clouds)
    assert got.shape == want.shape == (3, 256)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)
    assert dev.batch(clouds[:1]).device.type == torch.device(DEVICE).type


def test_the_latency_benchmark_names_the_device():
    from vinebench.bench.latency import measure

    rows = measure(["minkunext_vine"], [512], device=DEVICE, warmup=1, repeats=2)
    label = rows[0]["device"]
    if DEVICE.startswith("cuda"):
        assert label == f"cuda ({torch.cuda.get_device_name(torch.device(DEVICE))})"
    else:
        assert label.startswith("cpu (")
    assert rows[0]["median_ms"] > 0


@pytest.mark.parametrize("name", ["minkunext_vine", "minkloc3dv2"])
def test_a_training_step_on_the_device_gives_the_cpu_loss_and_gradients(name):
    """One multistage step of the trainer (augmented batch, chunks, the method's loss) on the
    device and on the CPU from the same weights."""
    from vinebench.bench.embed import random_scans
    from vinebench.train.augment import batch_augmentations
    from vinebench.train.cells import trainable_method
    from vinebench.methods.training import LossOptions
    from vinebench.train.multistage import multistage_step
    from vinebench.train.sampler import chunk_slices

    clouds = random_scans(8, 4000, seed=2)
    slices = chunk_slices(len(clouds), 4)
    pos = torch.zeros(8, 8, dtype=torch.bool)
    for a in range(0, 8, 2):
        pos[a, a + 1] = pos[a + 1, a] = True
    neg = ~pos & ~torch.eye(8, dtype=torch.bool)
    results = []
    for device in ("cpu", DEVICE):
        method = trainable_method(name, device)
        method.initialise(3)
        module = method.training_module().train()
        loss_fn = method.training_loss(LossOptions())

        def make_input(j, method=method):
            part = slices[j]
            return method.training_batch(clouds[part], batch_augmentations(
                7, 0, 0, range(part.start, part.stop)))

        where = next(module.parameters()).device
        assert where.type == torch.device(device).type
        loss = multistage_step(module, module, make_input, slices, loss_fn, pos.to(where),
                               neg.to(where))
        grads = {n: p.grad.detach().cpu() for n, p in module.named_parameters()
                 if p.grad is not None}
        results.append((loss, grads))
    (cpu_loss, cpu_grads), (dev_loss, dev_grads) = results
    assert dev_loss == pytest.approx(cpu_loss, rel=1e-3, abs=1e-4)
    assert cpu_grads.keys() == dev_grads.keys() and len(cpu_grads) > 10
    for n, g in cpu_grads.items():
        torch.testing.assert_close(dev_grads[n], g, rtol=1e-2, atol=1e-4, msg=n)
