"""The vineyard-aware part of an evaluation, gathered over a record's splits and pairs: what the
record's summary gets (vinebench.eval.outcomes, vinebench.eval.loopclosure) and what each pair's
sidecar entry keeps."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from vinebench.eval.loopclosure import METRICS_DOC, Candidates, curve, scores, transfer
from vinebench.eval.outcomes import public, summarise_outcomes

# The keys of a pair's sidecar entry that the vineyard scores add (schema 3).
PAIR_KEYS = ("top1", "top1_distance", "top1_class", "positive", "row_first_hit")


@dataclass(frozen=True)
class VineyardScores:
    summary: dict                     # top1_outcomes, row_recall_at, ..., strata, loop_closure
    curve: dict                       # the record's precision-recall curve (for the sidecar)
    per_split: list[Candidates]

    def record_fields(self, protocol: dict, split_labels: Sequence[str]) -> dict:
        """The record's new top-level fields, `transfer` on the protocols that have one."""
        out = {**self.summary, "metrics_doc": METRICS_DOC}
        moved = transfer(protocol.get("kind", ""), protocol.get("config", {}), split_labels,
                         self.per_split)
        if moved is not None:
            out["transfer"] = moved
        return out


def score_vineyard(split_docs: list[dict], details: Sequence[Sequence[dict]]) -> VineyardScores:
    """Scores over every pair, each split doc's `loop_closure`, and each pair doc's detail keys
    (the docs are updated in place)."""
    flat = [d for split in details for d in split]
    per_split = [Candidates.of(split) for split in details]
    for doc, own, cands in zip(split_docs, details, per_split):
        doc["loop_closure"] = scores(cands)
        for pair, detail in zip(doc["pairs"], own):
            pair.update(public(detail))
    everything = Candidates.of(flat)
    summary = summarise_outcomes(flat)
    summary["loop_closure"] = scores(everything)
    return VineyardScores(summary, curve(everything), per_split)
