"""A record's per-query top-1 retrievals: for every query of every pair, in record order, the
index of its top-1 database scan and its descriptor distance, in a binary file beside the record,
`<method>.top1-<sha>.bin.gz`.

They are kept apart from the detail sidecar because they are about 8 bytes a query that barely
compress: 4 to 5 MB on a zone protocol (778,100 queries), where all else the record needs (ranks,
top-1 classes, the loop-closure curve) is a few hundred kilobytes. The sidecar holds what the
summary numbers and the report derive from; this file holds what lets a user look up which scan a
query retrieved and at what distance. A record whose file is absent (a results folder kept in git
leaves them out) loads with everything but these two per-query fields; one whose file is there but
is not the one it names is refused.

Layout: MAGIC, a JSON header line {"queries": n}, then n little-endian int32 indices and n
float32 distances, gzip-compressed without a time stamp (the same content gives the same bytes).
A distance is the float32 the evaluation computed, read back as the float64 of its shortest
decimal form, as the evaluation reports it.
"""

from __future__ import annotations

import gzip
import json
import zlib
from collections.abc import Sequence

import numpy as np

MARK = ".top1-"
SUFFIX = ".bin.gz"
KEYS = ("top1", "top1_distance")
MAGIC = b"vinebench-top1 1\n"


def encode(pairs: Sequence[dict]) -> bytes | None:
    """The file's bytes for `pairs` (each with KEYS, one entry per query), or None when no pair
    has them; ValueError when some have them and others not, or a value does not fit."""
    have = [all(k in p for k in KEYS) for p in pairs]
    if not any(have):
        return None
    if not all(have):
        raise ValueError("top-1 retrievals for some pairs but not all")
    index = np.concatenate([np.asarray(p["top1"], np.int64) for p in pairs])
    distance = np.concatenate([np.asarray(p["top1_distance"], np.float64) for p in pairs])
    if len(index) != len(distance) or any(len(p["top1"]) != len(p["top1_distance"]) for p in pairs):
        raise ValueError("a pair has top-1 indices and distances of different lengths")
    if len(index) and (index.min() < 0 or index.max() > np.iinfo(np.int32).max):
        raise ValueError("a top-1 index is out of range")
    single = distance.astype(np.float32)
    if not np.array_equal(as_reported(single), distance):
        raise ValueError("a top-1 distance is not a float32 value as the evaluation reports it")
    header = json.dumps({"queries": int(len(index))}, allow_nan=False).encode() + b"\n"
    body = MAGIC + header + index.astype("<i4").tobytes() + single.astype("<f4").tobytes()
    return gzip.compress(body, compresslevel=6, mtime=0)


def decode(data: bytes, counts: Sequence[int]) -> list[dict]:
    """Per pair (`counts` queries each, in order) its KEYS as lists; ValueError when the bytes are
    not such a file or hold another number of queries."""
    try:
        body = gzip.decompress(data)
    except (OSError, EOFError, zlib.error) as exc:
        raise ValueError(str(exc)) from None
    if not body.startswith(MAGIC):
        raise ValueError("not a top-1 file")
    line_end = body.find(b"\n", len(MAGIC))
    try:
        n = int(json.loads(body[len(MAGIC):line_end])["queries"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"its header is malformed: {exc}") from None
    payload = body[line_end + 1:]
    if n != sum(counts) or len(payload) != 8 * n:
        raise ValueError(f"it holds {n} queries, the record {sum(counts)}")
    index = np.frombuffer(payload[:4 * n], "<i4").astype(np.int64)
    distance = as_reported(np.frombuffer(payload[4 * n:], "<f4"))
    bounds = np.cumsum([0, *counts])
    return [{"top1": index[a:b].tolist(), "top1_distance": distance[a:b].tolist()}
            for a, b in zip(bounds[:-1], bounds[1:])]


def as_reported(single: np.ndarray) -> np.ndarray:
    """Distances as the evaluation reports them: each float32 as the float64 of its shortest
    decimal form."""
    return single.astype(np.float32).astype(str).astype(np.float64)
