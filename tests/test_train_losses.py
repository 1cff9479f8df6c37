"""The training losses against hand-computed values, and their gradients (float64 gradcheck)."""

from __future__ import annotations

import math

import pytest
import torch

from vinebench.methods.losses import (batch_hard_contrastive, descriptor_loss, matryoshka,
                                      multi_descriptor_tsap, truncated_smooth_ap)
from vinebench.methods.training import LossOptions


def sig(x: float, tau: float) -> float:
    return 1.0 / (1.0 + math.exp(-x / tau))


def masks(n: int, positive_pairs, negative_pairs):
    pos = torch.zeros(n, n, dtype=torch.bool)
    neg = torch.zeros(n, n, dtype=torch.bool)
    for a, b in positive_pairs:
        pos[a, b] = pos[b, a] = True
    for a, b in negative_pairs:
        neg[a, b] = neg[b, a] = True
    return pos, neg


def line(*xs: float) -> torch.Tensor:
    return torch.tensor([[x] for x in xs], dtype=torch.float64)


def test_tsap_of_one_positive_per_anchor():
    # Items at 0, 1, 3 on a line: 0 and 1 are positives, 2 is a negative of both.
    e = line(0.0, 1.0, 3.0)
    pos, neg = masks(3, [(0, 1)], [(0, 2), (1, 2)])
    tau = 1.0
    ap0 = 1.0 / (1.0 + sig(-3.0 - -1.0, tau))   # s_02 - s_01
    ap1 = 1.0 / (1.0 + sig(-2.0 - -1.0, tau))   # s_12 - s_10; item 2 has no positive
    got = truncated_smooth_ap(e, pos, neg, k=4, tau=tau)
    assert got.item() == pytest.approx(1.0 - (ap0 + ap1) / 2, rel=1e-12)


def test_tsap_ranks_positives_among_positives_and_truncates_to_k():
    # Anchor 0 at 0 with positives at 1 and 2 and a negative at 1.5.
    e = line(0.0, 1.0, 2.0, 1.5)
    pos, neg = masks(4, [(0, 1), (0, 2)], [(0, 3)])
    tau = 0.5
    s01, s02, s03 = -1.0, -2.0, -1.5
    # positive 1: r_P = 1 + sig(s02 - s01); r_O = r_P + sig(s03 - s01)
    rp1 = 1 + sig(s02 - s01, tau)
    ap_pos1 = rp1 / (rp1 + sig(s03 - s01, tau))
    rp2 = 1 + sig(s01 - s02, tau)
    ap_pos2 = rp2 / (rp2 + sig(s03 - s02, tau))
    # anchors 1 and 2 have only anchor 0 as positive and no negative: AP 1
    want = 1 - (0.5 * (ap_pos1 + ap_pos2) + 1 + 1) / 3
    got = truncated_smooth_ap(e, pos, neg, k=4, tau=tau)
    assert got.item() == pytest.approx(want, rel=1e-12)
    # k = 1: anchor 0 keeps only its closest positive (1), but still ranks it against positive 2
    want_k1 = 1 - (ap_pos1 + 1 + 1) / 3
    assert truncated_smooth_ap(e, pos, neg, k=1, tau=tau).item() == pytest.approx(want_k1, rel=1e-12)


def test_tsap_ignores_pairs_that_are_neither_and_batches_without_positives():
    e = line(0.0, 1.0, 1.1, 5.0)
    pos, neg = masks(4, [(0, 1)], [(0, 3), (1, 3)])  # item 2 is neither for 0 and 1
    base = truncated_smooth_ap(e, pos, neg, tau=0.1)
    moved = e.clone()
    moved[2, 0] = 0.4  # closer to anchor 0 than its positive: changes nothing
    assert truncated_smooth_ap(moved, pos, neg, tau=0.1).item() == pytest.approx(base.item())
    none = torch.zeros(4, 4, dtype=torch.bool)
    e.requires_grad_(True)
    zero = truncated_smooth_ap(e, none, neg)
    assert zero.item() == 0.0
    zero.backward()
    assert not e.grad.any()


def test_tsap_is_near_zero_when_positives_come_first():
    e = line(0.0, 0.1, 10.0, 10.1)
    pos, neg = masks(4, [(0, 1), (2, 3)], [(0, 2), (0, 3), (1, 2), (1, 3)])
    assert truncated_smooth_ap(e, pos, neg, tau=0.01).item() == pytest.approx(0.0, abs=1e-12)


def test_matryoshka_is_the_weighted_sum_of_tsap_on_normalised_prefixes():
    g = torch.Generator().manual_seed(0)
    e = torch.randn(6, 8, generator=g, dtype=torch.float64)
    pos, neg = masks(6, [(0, 1), (2, 3), (4, 5)],
                     [(a, b) for a in range(6) for b in range(6) if a // 2 != b // 2 and a < b])
    dims, weights = (2, 4, 8), (1.0, 0.5, 0.25)
    want = sum(w * truncated_smooth_ap(torch.nn.functional.normalize(e[:, :d], dim=1), pos, neg,
                                       tau=0.1).item() for d, w in zip(dims, weights))
    assert matryoshka(e, pos, neg, dims, weights, tau=0.1).item() == pytest.approx(want, rel=1e-12)
    with pytest.raises(ValueError, match="one weight per prefix"):
        matryoshka(e, pos, neg, (2, 4), (1.0,))


def test_batch_hard_contrastive_by_hand():
    # Anchor 0: positives 1 (d 1) and 2 (d 3), negatives 3 (d 0.5) and 4 (d 4).
    e = line(0.0, 1.0, 3.0, 0.5, 4.0)
    pos, neg = masks(5, [(0, 1), (0, 2)], [(0, 3), (0, 4)])
    # anchors 1 and 2: positive 0, no negative -> skipped; 3, 4: no positive -> skipped.
    # anchor 0: hardest positive 2 (relu(3 - 0) = 3), hardest negative 3 (relu(1 - 0.5) = 0.5)
    got = batch_hard_contrastive(e, pos, neg, pos_margin=0.0, neg_margin=1.0)
    assert got.item() == pytest.approx(3.0 + 0.5)
    # Two anchors; the zero negative term of anchor 5 is left out of the negative mean.
    e2 = line(0.0, 1.0, 3.0, 0.5, 4.0, 10.0, 10.2, 20.0)
    pos2, neg2 = masks(8, [(0, 1), (0, 2), (5, 6)], [(0, 3), (0, 4), (5, 7)])
    # anchor 5: positive 6 (d 0.2), negative 7 (d 10 -> relu(1 - 10) = 0); anchor 6: positive 5,
    # no negative; 1, 2, 3, 4, 7: skipped.
    got2 = batch_hard_contrastive(e2, pos2, neg2)
    assert got2.item() == pytest.approx((3.0 + 0.2) / 2 + 0.5)


def test_multi_descriptor_tsap_sums_its_terms():
    g = torch.Generator().manual_seed(1)
    a = torch.randn(6, 4, generator=g, dtype=torch.float64)
    b = torch.randn(6, 3, generator=g, dtype=torch.float64)
    pos, neg = masks(6, [(0, 1), (2, 3), (4, 5)], [(0, 2), (1, 4), (3, 5), (0, 5)])
    t = lambda x: truncated_smooth_ap(x, pos, neg, tau=0.1).item()  # noqa: E731
    two = multi_descriptor_tsap((a, b), pos, neg, (1.0, 0.5), tau=0.1)
    assert two.item() == pytest.approx(t(a) + 0.5 * t(b), rel=1e-12)
    same = multi_descriptor_tsap((a, a), pos, neg, (1.0, 0.5), tau=0.1)
    assert same.item() == pytest.approx(1.5 * t(a), rel=1e-12)
    three = multi_descriptor_tsap((a, a), pos, neg, (1.0, 0.5), contrastive_weight=0.5, tau=0.1)
    c = batch_hard_contrastive(a, pos, neg).item()
    assert three.item() == pytest.approx(1.5 * t(a) + 0.5 * c, rel=1e-12)


def test_descriptor_loss_maps_each_config_loss():
    g = torch.Generator().manual_seed(2)
    e = torch.randn(6, 192, generator=g, dtype=torch.float64)
    i = torch.randn(6, 192, generator=g, dtype=torch.float64)
    out = {"global": e, "intermediate": i}
    pos, neg = masks(6, [(0, 1), (2, 3), (4, 5)], [(0, 2), (1, 4), (3, 5)])
    o = LossOptions()
    tsap = lambda x: truncated_smooth_ap(x, pos, neg).item()  # noqa: E731
    assert descriptor_loss("tsap", "global", None, None, o)(out, pos, neg).item() == tsap(e)
    assert descriptor_loss("multi_tsap", "global", "intermediate", None, o)(out, pos, neg).item() \
        == pytest.approx(tsap(e) + 0.5 * tsap(i))
    assert descriptor_loss("matryoshka", "intermediate", None, [64, 128, 192], o)(out, pos, neg).item() \
        == pytest.approx(matryoshka(i, pos, neg).item())
    with pytest.raises(ValueError, match="matryoshka"):
        descriptor_loss("matryoshka", "global", None, [64, 192], o)


def separated(n_pairs: int, dim: int, seed: int) -> torch.Tensor:
    """Embeddings whose distances are distinct and well apart (no topk ties under perturbation)."""
    g = torch.Generator().manual_seed(seed)
    centres = torch.arange(n_pairs, dtype=torch.float64)[:, None] * 0.7
    e = centres.repeat_interleave(2, 0) + 0.3 * torch.rand(2 * n_pairs, dim, generator=g,
                                                          dtype=torch.float64)
    return e.requires_grad_(True)


@pytest.mark.parametrize("name", ["tsap", "matryoshka", "contrastive", "multi"])
def test_losses_pass_gradcheck_in_float64(name):
    e = separated(4, 6, seed=3)
    n = e.shape[0]
    pairs = [(2 * i, 2 * i + 1) for i in range(4)]
    negs = [(a, b) for a in range(n) for b in range(a + 1, n) if abs(a // 2 - b // 2) >= 2]
    pos, neg = masks(n, pairs, negs)
    fn = {
        "tsap": lambda x: truncated_smooth_ap(x, pos, neg, k=2, tau=0.5),
        "matryoshka": lambda x: matryoshka(x, pos, neg, (2, 4, 6), (1.0, 0.5, 0.25), tau=0.5),
        "contrastive": lambda x: batch_hard_contrastive(x, pos, neg, 0.0, 1.0),
        "multi": lambda x: multi_descriptor_tsap((x, x[:, :3]), pos, neg, (1.0, 0.5),
                                                 contrastive_weight=0.5, tau=0.5),
    }[name]
    assert torch.autograd.gradcheck(fn, (e,), eps=1e-6, atol=1e-6)


def test_tsap_gradient_is_finite_with_duplicates_and_the_seed_temperature():
    e = separated(3, 4, seed=4).detach()
    e = torch.cat([e, e[:1]]).requires_grad_(True)  # an exact duplicate of item 0
    pos, neg = masks(7, [(0, 1), (2, 3), (4, 5), (0, 6)], [(0, 4), (1, 5), (2, 6)])
    truncated_smooth_ap(e, pos, neg, tau=0.01).backward()
    assert torch.isfinite(e.grad).all()
