"""The summary numbers of a result record, recomputed from its per-pair detail.

A record keeps its headline numbers (overall, per split, per Matryoshka prefix) beside the
first-hit ranks they were computed from (its sidecar, or inline in schema 1). A reader must not
serve numbers that the ranks do not give: `mismatches` recomputes every summary number from the
pairs and lists those that differ. A new summary field is one more entry of `recomputed`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from vinebench.eval.metrics import PairMetrics, Summary, from_first_hit, summarise

# The Summary fields a record keeps at its top level, and those a split keeps (its `pairs` is
# the list of pairs, not their count).
RECORD_FIELDS = ("recall_at", "recall_at_1pct", "mrr", "queries_evaluated", "queries_skipped",
                 "pairs", "pairs_without_matches")
SPLIT_FIELDS = ("recall_at", "recall_at_1pct", "mrr", "queries_evaluated", "queries_skipped",
                "pairs_without_matches")
PREFIX_FIELDS = ("recall_at", "recall_at_1pct", "mrr")
_TOLERANCE = 1e-9


def _pair(doc: dict) -> PairMetrics:
    return PairMetrics(doc["label"], doc["n_database"], doc["queries_evaluated"],
                       doc["queries_skipped"], doc.get("recall_at"), doc.get("recall_at_1pct"),
                       doc.get("mrr"))


def _fields(summary: Summary, names: tuple[str, ...]) -> dict[str, Any]:
    return {name: getattr(summary, name) for name in names}


def recomputed(record: dict) -> Iterator[tuple[str, dict, dict[str, Any]]]:
    """(where, the stored object, its numbers as the pairs give them) for each part of the
    record that holds summary numbers: the record itself, each split, each prefix."""
    every: list[PairMetrics] = []
    for split in record["splits"]:
        pairs = [_pair(p) for p in split.get("pairs", [])]
        every += pairs
        yield f"split {split.get('label')!r}", split, _fields(summarise(pairs), SPLIT_FIELDS)
    fields = tuple(f for f in RECORD_FIELDS if f in record)  # `pairs` is absent in old records
    yield "the record", record, _fields(summarise(every), fields)
    for dim in record.get("prefixes") or {}:
        ranks = [(p, (p.get("prefix_first_hit") or {}).get(dim))
                 for s in record["splits"] for p in s.get("pairs", [])]
        if any(r is None for _, r in ranks):
            continue  # a schema-1 record keeps no prefix ranks
        prefix = summarise([from_first_hit(p["label"], r, p["n_database"], p["queries_skipped"])
                            for p, r in ranks])
        yield f"prefix {dim}", record["prefixes"][dim], _fields(prefix, PREFIX_FIELDS)


def _same(stored: Any, computed: Any) -> bool:
    if isinstance(computed, list):
        return (isinstance(stored, list) and len(stored) == len(computed)
                and all(_same(a, b) for a, b in zip(stored, computed)))
    if computed is None or stored is None or isinstance(stored, bool):
        return stored is computed
    if not isinstance(stored, (int, float)):
        return False
    if isinstance(computed, int):
        return isinstance(stored, int) and stored == computed
    return math.isclose(stored, computed, rel_tol=_TOLERANCE, abs_tol=_TOLERANCE)


def _shown(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else repr(value)


def _first_difference(field: str, stored: Any, computed: Any) -> tuple[str, Any, Any]:
    """The element of a list field where stored and computed first differ, named field[i]."""
    if isinstance(stored, list) and isinstance(computed, list) and len(stored) == len(computed):
        for i, (a, b) in enumerate(zip(stored, computed)):
            if not _same(a, b):
                return f"{field}[{i}]", a, b
    return field, stored, computed


def mismatches(record: dict) -> list[str]:
    """Each summary number of `record` that its pairs do not give, as 'where field: stored X,
    the pairs give Y' (empty when all agree)."""
    out = []
    for where, stored, numbers in recomputed(record):
        for field, value in numbers.items():
            if not _same(stored.get(field), value):
                name, a, b = _first_difference(field, stored.get(field), value)
                out.append(f"{where} {name}: stored {_shown(a)}, its per-query ranks give "
                           f"{_shown(b)}")
    return out
