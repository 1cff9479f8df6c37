"""Training checkpoints: everything needed to continue a run as if it had never stopped.

A checkpoint holds the network, the optimiser, the schedule's epoch, the sampler, the loss history,
every random state (Python, NumPy, torch CPU and CUDA) and the identity of the training (method,
config hash, split hash, plan hash). It is written atomically once per epoch, so a killed run
leaves the last complete epoch behind; files load with torch.load(weights_only=True).
"""

from __future__ import annotations

import io
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vinebench.atomic import atomic_write_bytes
from vinebench.errors import VinebenchError

CHECKPOINT_SCHEMA = 1


class ResumeError(VinebenchError):
    """A checkpoint that cannot continue this training."""


def random_states() -> dict[str, Any]:
    np_state = np.random.get_state(legacy=False)
    states = {
        "python": random.getstate(),
        "numpy": {"bit_generator": np_state["bit_generator"],
                  "key": torch.from_numpy(np_state["state"]["key"].astype(np.int64)),
                  "pos": int(np_state["state"]["pos"]), "has_gauss": int(np_state["has_gauss"]),
                  "gauss": float(np_state["gauss"])},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def restore_random_states(states: dict[str, Any]) -> None:
    random.setstate(_as_tuple(states["python"]))
    n = states["numpy"]
    np.random.set_state({"bit_generator": n["bit_generator"],
                         "state": {"key": n["key"].numpy().astype(np.uint32), "pos": n["pos"]},
                         "has_gauss": n["has_gauss"], "gauss": n["gauss"]})
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def _as_tuple(value: Any) -> Any:
    """random.setstate wants nested tuples; a checkpoint round trip may hand back lists."""
    if isinstance(value, (list, tuple)):
        return tuple(_as_tuple(v) for v in value)
    return value


def save(path: Path, state: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save({"schema": CHECKPOINT_SCHEMA, **state}, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load(path: Path, identity: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint at `path`, refused unless it was made by the training `identity` names."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling errors come in many types
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ResumeError(f"checkpoint {path} is unreadable ({first}): delete it to train "
                          "afresh") from None
    if not isinstance(state, dict) or state.get("schema") != CHECKPOINT_SCHEMA:
        raise ResumeError(f"{path} is not a vinebench training checkpoint (schema "
                          f"{CHECKPOINT_SCHEMA}): delete it to train afresh")
    theirs = state.get("identity", {})
    for key in ("method", "config_hash", "split_hash", "plan_hash"):
        if theirs.get(key) != identity[key]:
            raise ResumeError(
                f"checkpoint {path} belongs to another training ({key} {theirs.get(key)!r}, this "
                f"run {identity[key]!r}; method {theirs.get('method')!r}): resume it with the "
                "same method, config, split and recipe, or delete it to train afresh")
    return state
