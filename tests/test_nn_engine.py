"""The sparse engine against dense torch convolutions on small grids.

Grids span [-8, 8) on every axis (negative coordinates included), with several batch items. A sparse
convolution must equal conv3d / conv_transpose3d of the same features scattered into a dense grid,
read back at the sparse output voxels, in values (fp32, 1e-4) and gradients (fp64 gradcheck).
"""

from __future__ import annotations

import itertools

import pytest
import torch
import torch.nn.functional as F

from vinebench.nn import (Convolution, ConvolutionTranspose, SparseTensor, cat, kernel_offsets)
from vinebench.nn.functional import SparseConvolutionFunction, global_avg, global_max

LO, SIZE = -8, 16  # grid [-8, 8): LO is a multiple of 4, so strided voxels land on dense indices


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def random_voxels(batch: int, density: float, seed: int, stride: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    axis = torch.arange(LO, LO + SIZE, stride)
    grid = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    parts = []
    for b in range(batch):
        keep = torch.rand(grid.shape[0], generator=g) < density
        pts = grid[keep]
        parts.append(torch.cat([torch.full((len(pts), 1), b), pts], 1))
    return torch.cat(parts)


def dense_of(x: SparseTensor, batch: int, stride: int = 1) -> torch.Tensor:
    """(B, C, X, Y, Z) grid of x's features at dense index (c - LO) / stride."""
    n = SIZE // stride
    d = x.features.new_zeros((batch, x.features.shape[1], n, n, n))
    c = x.coordinates
    idx = (c[:, 1:] - LO) // stride
    d[c[:, 0], :, idx[:, 0], idx[:, 1], idx[:, 2]] = x.features
    return d


def read_dense(d: torch.Tensor, coords: torch.Tensor, stride: int, shift: int = 0) -> torch.Tensor:
    idx = (coords[:, 1:] - LO) // stride + shift
    return d[coords[:, 0], :, idx[:, 0], idx[:, 1], idx[:, 2]]


def dense_weight(kernel: torch.Tensor, k: int, transposed: bool) -> torch.Tensor:
    """ME kernel (K, C_in, C_out), x fastest -> conv3d (C_out, C_in, kx, ky, kz) or conv_transpose3d
    (C_in, C_out, kx, ky, kz)."""
    w = kernel.reshape(k, k, k, kernel.shape[-2], kernel.shape[-1])  # [z, y, x, in, out]
    return w.permute(3, 4, 2, 1, 0) if transposed else w.permute(4, 3, 2, 1, 0)


def pad_lo(k: int) -> int:
    return k // 2 if k % 2 else 0


def dense_conv(x: SparseTensor, kernel: torch.Tensor, k: int, stride: int, batch: int,
               in_stride: int = 1) -> torch.Tensor:
    d = dense_of(x, batch, in_stride)
    lo = pad_lo(k)
    d = F.pad(d, (lo, k - 1 - lo) * 3)
    return F.conv3d(d, dense_weight(kernel, k, False), stride=stride)


CASES = list(itertools.product([1, 2, 3, 5], [1, 2]))


@pytest.mark.parametrize("k,stride", CASES)
def test_convolution_equals_dense_conv3d(k, stride):
    batch = 3
    coords = random_voxels(batch, 0.3, seed=10 * k + stride)
    torch.manual_seed(k + 7 * stride)
    x = SparseTensor.from_coordinates(coords, torch.randn(len(coords), 4))
    conv = Convolution(4, 5, kernel_size=k, stride=stride)
    with torch.no_grad():
        conv.kernel.normal_()
    y = conv(x)
    assert y.stride == stride
    expect_coords = torch.unique(torch.cat([coords[:, :1], torch.div(
        coords[:, 1:], stride, rounding_mode="floor") * stride], 1), dim=0)
    assert torch.equal(y.coordinates, expect_coords)
    kernel = conv.kernel if conv.kernel.dim() == 3 else conv.kernel.unsqueeze(0)
    dense = dense_conv(x, kernel.detach(), k, stride, batch)
    want = read_dense(dense, y.coordinates, stride)
    torch.testing.assert_close(y.features, want, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("k", [1, 2, 3, 5])
@pytest.mark.parametrize("stride", [1, 2])
def test_transposed_convolution_equals_dense_conv_transpose3d(k, stride):
    batch = 2
    fine = random_voxels(batch, 0.35, seed=100 + k)
    torch.manual_seed(3 * k + stride)
    x_fine = SparseTensor.from_coordinates(fine, torch.randn(len(fine), 3))
    coarse_set = x_fine.manager.coordinate_set(stride)
    x = SparseTensor(torch.randn(len(coarse_set), 3), x_fine.manager, coarse_set)
    tconv = ConvolutionTranspose(3, 4, kernel_size=k, stride=stride)
    with torch.no_grad():
        tconv.kernel.normal_()
    y = tconv(x)
    assert y.same_voxels(x_fine)
    kernel = tconv.kernel if tconv.kernel.dim() == 3 else tconv.kernel.unsqueeze(0)
    d = dense_of(x, batch, stride)
    full = F.conv_transpose3d(d, dense_weight(kernel.detach(), k, True), stride=stride)
    short = SIZE + pad_lo(k) - full.shape[-1]
    if short > 0:  # fine voxels past the last kernel tap receive nothing
        full = F.pad(full, (0, short) * 3)
    want = read_dense(full, y.coordinates, 1, shift=pad_lo(k))
    torch.testing.assert_close(y.features, want, atol=1e-4, rtol=1e-4)


def test_convolution_at_tensor_stride_two_scales_its_offsets():
    batch = 2
    coords = random_voxels(batch, 0.5, seed=5, stride=2)
    x = SparseTensor.from_coordinates(coords, torch.randn(len(coords), 2), stride=2)
    for k, stride in [(3, 1), (2, 2), (3, 2)]:
        conv = Convolution(2, 3, kernel_size=k, stride=stride)
        y = conv(x)
        assert y.stride == 2 * stride
        dense = F.conv3d(F.pad(dense_of(x, batch, 2), (pad_lo(k), k - 1 - pad_lo(k)) * 3),
                         dense_weight(conv.kernel.detach(), k, False), stride=stride)
        torch.testing.assert_close(y.features, read_dense(dense, y.coordinates, 2 * stride),
                                   atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("k,stride", CASES)
def test_convolution_gradients_pass_gradcheck(k, stride):
    coords = random_voxels(2, 0.3, seed=k * 31 + stride, stride=1)
    coords = coords[(coords[:, 1:].abs() <= 2).all(1)]  # keep it small: fp64 gradcheck is O(n^2)
    cin, cout = (2, 3) if k < 5 else (1, 1)
    x = SparseTensor.from_coordinates(coords, torch.randn(len(coords), cin, dtype=torch.float64))
    kmap = x.manager.kernel_map(1, stride, k)
    assert k == 1 or kmap.pairs > kmap.n_out  # some outputs read several inputs
    weight = torch.randn(len(kernel_offsets(k)), cin, cout, dtype=torch.float64, requires_grad=True)
    feats = x.features.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda f, w: SparseConvolutionFunction.apply(f, w, kmap),
                                    (feats, weight))
    tmap = x.manager.transposed_map(stride, 1, k)
    coarse = torch.randn(tmap.n_in, cout, dtype=torch.float64, requires_grad=True)
    wt = torch.randn(len(kernel_offsets(k)), cout, cin, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f, w: SparseConvolutionFunction.apply(f, w, tmap),
                                    (coarse, wt))


def test_module_gradients_match_dense_autograd():
    batch = 2
    coords = random_voxels(batch, 0.3, seed=77)
    feats = torch.randn(len(coords), 3, dtype=torch.float64, requires_grad=True)
    x = SparseTensor.from_coordinates(coords, feats)
    conv = Convolution(3, 4, kernel_size=3, stride=2).double()
    y = conv(x)
    g = torch.randn_like(y.features)
    (y.features * g).sum().backward()

    xd = dense_of(x, batch).detach().requires_grad_(True)
    w = dense_weight(conv.kernel.detach(), 3, False).clone().requires_grad_(True)
    yd = F.conv3d(F.pad(xd, (1, 1) * 3), w, stride=2)
    gd = torch.zeros_like(yd)
    idx = (y.coordinates[:, 1:] - LO) // 2
    gd[y.coordinates[:, 0], :, idx[:, 0], idx[:, 1], idx[:, 2]] = g
    (yd * gd).sum().backward()
    torch.testing.assert_close(feats.grad, read_dense(xd.grad, coords, 1))
    torch.testing.assert_close(conv.kernel.grad,
                               w.grad.permute(4, 3, 2, 1, 0).reshape(27, 3, 4))


def test_kernel_maps_are_cached_per_stride_and_kernel_size():
    coords = random_voxels(2, 0.3, seed=1)
    x = SparseTensor.from_coordinates(coords, torch.randn(len(coords), 1))
    m = x.manager
    assert m.kernel_map(1, 1, 3) is m.kernel_map(1, 1, 3)
    assert m.kernel_map(1, 2, 2) is not m.kernel_map(1, 1, 3)
    assert m.transposed_map(2, 1, 2).transposed() is m.kernel_map(1, 2, 2)


def test_offsets_follow_minkowski_order():
    assert kernel_offsets(2) == [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0),
                                 (0, 0, 1), (1, 0, 1), (0, 1, 1), (1, 1, 1)]
    k3 = kernel_offsets(3)
    assert k3[0] == (-1, -1, -1) and k3[1] == (0, -1, -1) and k3[3] == (-1, 0, -1)
    assert k3[13] == (0, 0, 0) and len(kernel_offsets(5)) == 125


def test_strided_coordinates_round_down_for_negative_values():
    coords = torch.tensor([[0, -1, -3, 5], [0, -2, 2, 1], [1, -1, -3, 5]])
    x = SparseTensor.from_coordinates(coords, torch.ones(3, 1))
    s4 = x.manager.coordinate_set(4).coordinates.tolist()
    assert s4 == [[0, -4, -4, 4], [0, -4, 0, 0], [1, -4, -4, 4]]


def test_pooling_cat_and_empty_batch_items():
    coords = torch.tensor([[0, 0, 0, 0], [0, 1, 0, 0], [2, 5, -5, 1]])  # item 1 has no voxels
    feats = torch.tensor([[1.0, -2.0], [3.0, 4.0], [5.0, 6.0]])
    x = SparseTensor.from_coordinates(coords, feats, batch_size=3)
    torch.testing.assert_close(global_avg(x.features, x.batch_index, 3),
                               torch.tensor([[2.0, 1.0], [0.0, 0.0], [5.0, 6.0]]))
    torch.testing.assert_close(global_max(x.features, x.batch_index, 3),
                               torch.tensor([[3.0, 4.0], [0.0, 0.0], [5.0, 6.0]]))
    both = cat(x, x.replace(x.features * 2))
    assert both.features.shape == (3, 4)
    other = SparseTensor.from_coordinates(coords, feats, batch_size=3)
    with pytest.raises(ValueError, match="same voxels"):
        cat(x, other)
    with pytest.raises(ValueError, match="unique"):
        SparseTensor.from_coordinates(torch.tensor([[0, 1, 1, 1], [0, 1, 1, 1]]), torch.ones(2, 1))


@pytest.mark.parametrize("density", [0.004, 0.02, 0.4])
def test_kernel_maps_agree_across_search_strategies(monkeypatch, density):
    """Hash or sorted search, with or without the broad phase: the same pairs per offset."""
    import vinebench.nn.coords as co

    coords = random_voxels(3, density, seed=9)
    maps = {}
    for search, broad in [("sorted", False), ("hash", False), ("hash", True), ("sorted", True)]:
        monkeypatch.setattr(co, "SEARCH", search)
        monkeypatch.setattr(co, "BROAD_PHASE", broad)
        x = SparseTensor.from_coordinates(coords, torch.ones(len(coords), 1))
        got = {}
        for spec in [(1, 1, 3), (1, 1, 5), (2, 2, 3), (1, 2, 2), (1, 2, 3), (2, 4, 2)]:
            km = x.manager.kernel_map(*spec)
            got[spec] = (km.identity, {k: sorted(zip(km.in_index[s:e].tolist(),
                                                     km.out_index[s:e].tolist()))
                                       for k, s, e in km.segments})
        maps[(search, broad)] = got
    first = next(iter(maps.values()))
    for other in maps.values():
        assert other == first


def test_broad_phase_on_sparse_clouds_finds_every_pair(monkeypatch):
    """Isolated voxels far apart plus small clusters straddling cell borders: the pruned search
    must find exactly the pairs a brute-force comparison finds."""
    import vinebench.nn.coords as co

    g = torch.Generator().manual_seed(3)
    lone = torch.randint(-400, 400, (300, 3), generator=g) * 7
    seeds = torch.randint(-50, 50, (20, 3), generator=g) * 13
    cluster = (seeds.unsqueeze(1) + torch.randint(-2, 3, (20, 4, 3), generator=g)).reshape(-1, 3)
    pts = torch.unique(torch.cat([lone, cluster]), dim=0)
    coords = torch.cat([torch.cat([torch.full((len(pts), 1), b), pts], 1) for b in range(2)])
    for k in (3, 5):
        want = set()
        c = coords.tolist()
        index = {tuple(v): i for i, v in enumerate(c)}
        offsets = kernel_offsets(k)
        for o_row, (b, x, y, z) in enumerate(c):
            for j, (dx, dy, dz) in enumerate(offsets):
                i_row = index.get((b, x + dx, y + dy, z + dz))
                if i_row is not None and (dx, dy, dz) != (0, 0, 0):
                    want.add((j, i_row, o_row))
        for broad in (True, False):
            monkeypatch.setattr(co, "BROAD_PHASE", broad)
            x = SparseTensor.from_coordinates(coords, torch.ones(len(coords), 1))
            x.manager.coordinate_set(2 * (k // 2))  # let the k = 3 map use its broad phase too
            km = x.manager.kernel_map(1, 1, k)
            order = x.manager.input_order.tolist()  # sorted row -> row of `coords`
            got = {(j, order[i], order[o]) for j, s, e in km.segments
                   for i, o in zip(km.in_index[s:e].tolist(), km.out_index[s:e].tolist())}
            assert got == want and len(want) > 0


def plain_sum(x: torch.Tensor, weight: torch.Tensor, kmap) -> torch.Tensor:
    """The convolution as the plain sum: the identity product, then each offset's products added
    onto their rows one offset after the other."""
    want = x.new_zeros((kmap.n_out, weight.shape[2]))
    if kmap.identity is not None:
        want = x.mm(weight[kmap.identity])
    for off, s, e in kmap.segments:
        want.index_add_(0, kmap.out_index[s:e], x.index_select(0, kmap.in_index[s:e]).mm(weight[off]))
    return want


@pytest.mark.parametrize("k,stride", [(3, 1), (2, 2), (3, 2), (5, 1)])
def test_convolution_gives_the_offset_by_offset_sums_bit_for_bit(k, stride):
    from vinebench.nn.functional import sparse_conv

    coords = random_voxels(2, 0.4, seed=5 + k)
    x = SparseTensor.from_coordinates(coords, torch.randn(len(coords), 16))
    kmap = x.manager.kernel_map(1, stride, k)
    assert kmap.pairs > kmap.n_out
    weight = torch.randn(kmap.kernel_volume, 16, 24)
    assert torch.equal(sparse_conv(x.features, weight, kmap), plain_sum(x.features, weight, kmap))
    # the transposed convolution and the gradient of the input sum along the swapped pairs
    back = kmap.transposed()
    grad = torch.randn(kmap.n_out, 24)
    assert torch.equal(sparse_conv(grad, weight.transpose(1, 2).contiguous(), back),
                       plain_sum(grad, weight.transpose(1, 2), back))
    xin = x.features.clone().requires_grad_(True)
    SparseConvolutionFunction.apply(xin, weight, kmap).backward(grad)
    assert torch.equal(xin.grad, plain_sum(grad, weight.transpose(1, 2), back))


def test_row_sums_add_each_rows_products_in_pair_order():
    from vinebench.nn.kernelmap import RowSums

    rows = torch.tensor([2, 0, 2, 3, 2, 0])  # row 1 has no pair
    plan = RowSums.of(rows, 4)
    assert plan.order.tolist() == [2, 0, 3, 1] and plan.sizes == [3, 2, 1]
    assert plan.position[plan.order].tolist() == [0, 1, 2, 3]
    # rank 0: pairs 0 (row 2), 1 (row 0), 3 (row 3); rank 1: 2 (row 2), 5 (row 0); rank 2: 4
    assert plan.pairs.tolist() == [0, 1, 3, 2, 5, 4]
    # products whose sums depend on the order: 1 + 1e8 - 1e8 is 0 in float32, 1e8 - 1e8 + 1 is 1
    products = torch.tensor([[1.0], [5.0], [1e8], [7.0], [-1e8], [6.0]])
    out = plan.add(torch.tensor([[0.5], [9.0], [0.0], [-1.0]]), products)
    assert out[:, 0].tolist() == [11.5, 9.0, 0.0, 6.0]
    assert plan.add(torch.zeros(4, 1), torch.tensor([[1e8], [0.0], [-1e8], [0.0], [1.0], [0.0]]))[
        2, 0].item() == 1.0
    empty = RowSums.of(torch.empty(0, dtype=torch.int64), 3)
    assert empty.sizes == [] and torch.equal(empty.add(torch.ones(3, 2), torch.empty(0, 2)),
                                              torch.ones(3, 2))
