"""The point networks run channels-last, as matrix products: they must equal the same modules run as
the convolutions over (B, C, N, ...) that their weights are shaped for, in eval and training mode.
Both run in float64: in training mode the T-Nets' batch statistics over three clouds magnify float32
rounding enough to change a nearest neighbour in feature space."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
import torch.nn.functional as F  # noqa: E402

from vinebench.methods.pointnet_nets import TNet, build_network  # noqa: E402
from vinebench.methods.pointnet_ops import knn  # noqa: E402


def reference_tnet(t: TNet, x):
    """x (B, 1, N, 3) or (B, k, N, 1), through the modules as convolutions."""
    norm = (lambda name, y: getattr(t, name)(y)) if t.use_bn else (lambda name, y: y)
    x = F.relu(norm("bn1", t.conv1(x)))
    x = F.relu(norm("bn2", t.conv2(x)))
    x = F.relu(norm("bn3", t.conv3(x))).amax(dim=(2, 3))
    x = F.relu(norm("bn4", t.fc1(x)))
    x = F.relu(norm("bn5", t.fc2(x)))
    return (t.fc3(x) + torch.eye(t.k, dtype=x.dtype).reshape(1, -1)).view(-1, t.k, t.k)


def nchw(x):
    """(B, N, C) -> (B, C, N, 1)."""
    return x.transpose(1, 2).unsqueeze(3)


def neighbours(points, k):
    """(B, N, k) indices of the k nearest points by full pairwise distances."""
    return torch.cdist(points, points).topk(k, dim=2, largest=False).indices


def gather(x, index):
    """(B, C, N, 1) at (B, N, k) -> (B, C, N, k), explicitly."""
    b = torch.arange(x.shape[0])[:, None, None]
    return x.squeeze(3).transpose(1, 2)[b, index].permute(0, 3, 1, 2)


def reference_pointnet(f, xyz):
    x = xyz @ reference_tnet(f.stn, xyz.unsqueeze(1))
    x = F.relu(f.bn1(f.conv1(x.unsqueeze(1))))
    x = F.relu(f.bn2(f.conv2(x)))
    x = nchw(x.squeeze(3).transpose(1, 2) @ reference_tnet(f.feature_trans, x))
    x = F.relu(f.bn3(f.conv3(x)))
    x = F.relu(f.bn4(f.conv4(x)))
    return f.bn5(f.conv5(x)).squeeze(3).transpose(1, 2)


def reference_lpd(f, points):
    xyz, local = points[..., :3], points[..., 3:]
    x = torch.cat([xyz @ reference_tnet(f.stn, xyz.unsqueeze(1)), local], dim=2)
    x = F.relu(f.conv2(F.relu(f.conv1(x.unsqueeze(1)))))                          # (B, 64, N, 1)
    flat = x.squeeze(3).transpose(1, 2)
    near = neighbours(flat @ reference_tnet(f.feature_trans, x), f.k)
    centre = x.expand(-1, -1, -1, f.k)
    edges = torch.cat([centre, gather(x, near) - centre], dim=1)
    x = F.relu(f.dg_bn1(f.dg_conv1(edges)))
    x = F.relu(f.dg_bn2(f.dg_conv2(x))).amax(dim=3, keepdim=True)
    x = gather(x, neighbours(xyz, f.k))
    x = F.relu(f.sn_bn1(f.sn_conv1(x)))
    x = F.relu(f.sn_bn2(f.sn_conv2(x))).amax(dim=3, keepdim=True)
    x = F.relu(f.conv5(F.relu(f.conv4(F.relu(f.conv3(x))))))
    return F.normalize(x.squeeze(3).transpose(1, 2), dim=2)


def _scrambled(name: str):
    """The network with random weights and BatchNorm statistics, so that no layer is an identity."""
    torch.manual_seed(3)
    net = build_network(name)
    with torch.no_grad():
        for module in net.modules():
            if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
                module.running_mean.uniform_(-0.2, 0.2)
                module.running_var.uniform_(0.5, 2.0)
                module.weight.uniform_(0.5, 1.5)
                module.bias.uniform_(-0.2, 0.2)
        for t in (net.point_net.stn, net.point_net.feature_trans):
            t.fc3.weight.normal_(0, 0.05)
    return net.double()


def _points(name: str, n: int = 256):
    torch.manual_seed(4)
    xyz = torch.rand(3, n, 3) * 2 - 1
    points = xyz if name == "pointnetvlad" else torch.cat([xyz, torch.rand(3, n, 10)], dim=2)
    return points.double()


REFERENCES = {"pointnetvlad": reference_pointnet, "lpdnet": reference_lpd}


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_point_features_equal_the_convolutions_in_eval_mode(name):
    net = _scrambled(name).eval()
    points = _points(name)
    with torch.no_grad():
        got, want = net.point_net(points), REFERENCES[name](net.point_net, points)
    assert got.shape == (3, 256, 1024)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_point_features_and_batch_statistics_equal_the_convolutions_in_training_mode(name):
    points = _points(name)
    nets = [_scrambled(name).train(), _scrambled(name).train()]
    got = nets[0].point_net(points)
    want = REFERENCES[name](nets[1].point_net, points)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    got.square().sum().backward()
    want.square().sum().backward()
    for (key, a), b in zip(nets[0].state_dict().items(), nets[1].state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=key)
    grads = [[p.grad for p in n.point_net.parameters()] for n in nets]
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4)


def test_t_nets_take_channels_last_points_and_features():
    with torch.no_grad():
        t3, t64 = TNet(3, use_bn=True).eval(), TNet(64, use_bn=False)
        x3, x64 = torch.randn(2, 50, 3), torch.randn(2, 50, 64)
        torch.testing.assert_close(t3(x3), reference_tnet(t3, x3.unsqueeze(1)))
        torch.testing.assert_close(t64(x64), reference_tnet(t64, nchw(x64)))


@pytest.mark.parametrize("dims", [3, 64])
def test_nearest_neighbours_are_those_of_the_full_distance_matrix(dims):
    torch.manual_seed(5)
    points = torch.rand(2, 300, dims) * 2 - 1
    got = knn(points, 20)
    assert got.shape == (2, 300, 20) and got.dtype == torch.int64
    assert (got[:, :, 0] == torch.arange(300)).all()
    want = torch.cdist(points.double(), points.double()).topk(20, dim=2, largest=False).indices
    assert torch.equal(got.sort(dim=2).values, want.sort(dim=2).values)
