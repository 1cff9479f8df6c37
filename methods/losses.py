"""Training losses on one batch's descriptors (docs/reference.md section 3).

Every loss takes embeddings (n, d) and two (n, n) boolean masks with a False diagonal: `positives`
(pairs within the positive radius) and `negatives` (pairs beyond the non-negative radius); a pair
that is neither plays no part. Similarity is the negative Euclidean distance of the raw
descriptors, as in the seed (MinkLoc3Dv2's TruncatedSmoothAP with similarity 'euclidean').

- `truncated_smooth_ap`: 1 - mean over anchors with a positive of the smooth AP of their k most
  similar positives (MinkLoc3Dv2's TruncatedSmoothAP);
- `matryoshka`: the weighted sum of TSAP over L2-normalised prefixes (the seed's MRL);
- `multi_descriptor_tsap`: the weighted sum of TSAP over several descriptors of the same batch,
  optionally plus batch-hard contrastive on the first (design choices 5-7);
- `batch_hard_contrastive`: hardest positive and hardest negative per anchor, contrastive loss on
  their distances, each part averaged over its non-zero terms (pytorch-metric-learning's
  ContrastiveLoss with AvgNonZeroReducer, as MinkLoc3Dv2 and the seed use it).

`descriptor_loss` builds the loss of a method config: a function of {layer: descriptors}.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import torch
import torch.nn.functional as F

from vinebench.methods.training import LossOptions

LossFunction = Callable[[Mapping[str, torch.Tensor], torch.Tensor, torch.Tensor], torch.Tensor]


def _check(embeddings: torch.Tensor, positives: torch.Tensor, negatives: torch.Tensor
           ) -> tuple[torch.Tensor, torch.Tensor]:
    n = embeddings.shape[0]
    if embeddings.dim() != 2:
        raise ValueError(f"embeddings must be (n, d), not {tuple(embeddings.shape)}")
    for name, mask in (("positives", positives), ("negatives", negatives)):
        if tuple(mask.shape) != (n, n):
            raise ValueError(f"{name} must be ({n}, {n}), not {tuple(mask.shape)}")
    pos = positives.to(device=embeddings.device, dtype=torch.bool)
    neg = negatives.to(device=embeddings.device, dtype=torch.bool)
    return pos, neg


def _sigmoid(x: torch.Tensor, tau: float) -> torch.Tensor:
    """sigmoid(x / tau) with the exponent clamped to [-50, 50], as the seed's loss_utils."""
    return 1.0 / (1.0 + torch.exp(torch.clamp(-x / tau, -50.0, 50.0)))


def truncated_smooth_ap(embeddings: torch.Tensor, positives: torch.Tensor, negatives: torch.Tensor,
                        k: int = 4, tau: float = 0.01) -> torch.Tensor:
    """1 - mean AP: for each anchor q and each of its k most similar positives p,
    r_P = 1 + sum over the other positives z of sigma(s_qz - s_qp), r_Omega = r_P + the same sum
    over the negatives, AP_q = mean over q's selected positives of r_P / r_Omega. Anchors without
    a positive do not count; a batch where none has one gives 0."""
    pos, neg = _check(embeddings, positives, negatives)
    n = embeddings.shape[0]
    if n < 2 or not pos.any():
        return embeddings.sum() * 0.0
    s = -torch.cdist(embeddings, embeddings)
    k = min(k, n)
    ranked = s.detach().masked_fill(~pos, float("-inf"))
    closest = torch.topk(ranked, k=k, dim=1, largest=True, sorted=True).indices  # (n, k)
    diff = s.unsqueeze(1) - s.gather(1, closest).unsqueeze(2)  # (n, k, n): s_qz - s_qp
    sig = _sigmoid(diff, tau)
    not_itself = torch.ones_like(sig).scatter_(2, closest.unsqueeze(2), 0.0)
    r_p = 1.0 + (sig * pos.unsqueeze(1) * not_itself).sum(dim=2)
    r_omega = r_p + (sig * neg.unsqueeze(1)).sum(dim=2)
    valid = pos.gather(1, closest)  # picks past an anchor's last positive are not positives
    n_valid = valid.sum(dim=1)
    has = n_valid > 0
    ap = ((r_p / r_omega) * valid)[has].sum(dim=1) / n_valid[has]
    return 1.0 - ap.mean()


def matryoshka(embeddings: torch.Tensor, positives: torch.Tensor, negatives: torch.Tensor,
               dims: Sequence[int] = (64, 128, 192), weights: Sequence[float] = (1.0, 0.5, 0.25),
               **kw) -> torch.Tensor:
    """sum_d w_d * TSAP(normalize(e[:, :d])) (not divided by the weights' sum); `kw` go to TSAP."""
    if len(dims) != len(weights) or not dims:
        raise ValueError(f"matryoshka needs one weight per prefix: dims {tuple(dims)}, weights "
                         f"{tuple(weights)}")
    if max(dims) > embeddings.shape[1]:
        raise ValueError(f"prefix {max(dims)} is longer than the {embeddings.shape[1]}-D embeddings")
    total = embeddings.new_zeros(())
    for d, w in zip(dims, weights):
        prefix = F.normalize(embeddings[:, :d], p=2.0, dim=1)
        total = total + w * truncated_smooth_ap(prefix, positives, negatives, **kw)
    return total


def batch_hard_contrastive(embeddings: torch.Tensor, positives: torch.Tensor, negatives: torch.Tensor,
                           pos_margin: float = 0.0, neg_margin: float = 1.0) -> torch.Tensor:
    """For every anchor with a positive and a negative: its farthest positive p and nearest
    negative m; loss = mean of the non-zero relu(d_qp - pos_margin) + mean of the non-zero
    relu(neg_margin - d_qm) (a part with no non-zero term adds 0)."""
    pos, neg = _check(embeddings, positives, negatives)
    keep = pos.any(dim=1) & neg.any(dim=1)
    if not keep.any():
        return embeddings.sum() * 0.0
    d = torch.cdist(embeddings, embeddings)
    with torch.no_grad():
        hardest_pos = d.masked_fill(~pos, float("-inf")).argmax(dim=1)
        hardest_neg = d.masked_fill(~neg, float("inf")).argmin(dim=1)
    anchors = keep.nonzero().squeeze(1)
    pos_loss = F.relu(d[anchors, hardest_pos[anchors]] - pos_margin)
    neg_loss = F.relu(neg_margin - d[anchors, hardest_neg[anchors]])
    return _mean_non_zero(pos_loss) + _mean_non_zero(neg_loss)


def _mean_non_zero(losses: torch.Tensor) -> torch.Tensor:
    count = int((losses > 0).sum())
    return losses.sum() / count if count else losses.sum() * 0.0


def multi_descriptor_tsap(descriptors: Sequence[torch.Tensor], positives: torch.Tensor,
                          negatives: torch.Tensor, weights: Sequence[float] = (1.0, 0.5),
                          contrastive_weight: float | None = None, pos_margin: float = 0.0,
                          neg_margin: float = 1.0, **kw) -> torch.Tensor:
    """sum_i w_i * TSAP(descriptors[i]), plus contrastive_weight * batch-hard contrastive of
    descriptors[0] when given (the three-term variant). The same tensor may appear twice."""
    if len(descriptors) != len(weights) or not descriptors:
        raise ValueError(f"multi_descriptor_tsap needs one weight per descriptor: "
                         f"{len(descriptors)} descriptors, weights {tuple(weights)}")
    total = descriptors[0].new_zeros(())
    for e, w in zip(descriptors, weights):
        total = total + w * truncated_smooth_ap(e, positives, negatives, **kw)
    if contrastive_weight is not None:
        total = total + contrastive_weight * batch_hard_contrastive(
            descriptors[0], positives, negatives, pos_margin=pos_margin, neg_margin=neg_margin)
    return total


def descriptor_loss(loss: str, layer: str, second: str | None, nested_dims: Sequence[int] | None,
                    options: LossOptions) -> LossFunction:
    """The loss named by a method config, as a function of the batch's {layer: descriptors}."""
    o = options
    tsap = {"k": o.k, "tau": o.tau}
    if loss == "tsap":
        return lambda out, p, n: truncated_smooth_ap(out[layer], p, n, **tsap)
    if loss == "contrastive":
        return lambda out, p, n: batch_hard_contrastive(out[layer], p, n, o.pos_margin, o.neg_margin)
    if loss == "matryoshka":
        dims = tuple(nested_dims or ())
        if len(dims) != len(o.matryoshka_weights):
            raise ValueError(f"matryoshka: {len(dims)} prefixes {dims} but "
                             f"{len(o.matryoshka_weights)} weights {o.matryoshka_weights}")
        return lambda out, p, n: matryoshka(out[layer], p, n, dims, o.matryoshka_weights, **tsap)
    if loss in ("multi_tsap", "multi_tsap3") and second is not None:
        third = o.third_weight if loss == "multi_tsap3" else None
        return lambda out, p, n: multi_descriptor_tsap(
            (out[layer], out[second]), p, n, (1.0, o.second_weight), third, o.pos_margin,
            o.neg_margin, **tsap)
    raise ValueError(f"no loss {loss!r} (second descriptor {second!r})")
