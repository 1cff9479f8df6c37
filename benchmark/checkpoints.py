"""Reading checkpoint files of tensors, with a clear message for every way a file can be wrong.

Checkpoints are only ever read with `torch.load(weights_only=True)`: a file that holds arbitrary
Python objects is refused, never unpickled.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vinebench.errors import VinebenchError

_ZIP_MAGIC = b"PK\x03\x04"       # torch.save's default (zip) format
_PICKLE_PROTOCOLS = (b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")  # the legacy format


class WeightsError(VinebenchError):
    """A checkpoint that cannot be read or does not fit the network."""


def check_checkpoint_file(path: Path | str) -> Path:
    """The path, if it names a readable file that looks like a torch.save checkpoint."""
    path = Path(path)
    if not path.exists():
        raise WeightsError(f"weights file {path} does not exist: check the path")
    if path.is_dir():
        raise WeightsError(f"weights file {path} is a directory, not a checkpoint file: pass the "
                           "checkpoint inside it")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise WeightsError(f"weights file {path} cannot be read: {exc.strerror}") from None
    if not (head.startswith(_ZIP_MAGIC) or head[:2] in _PICKLE_PROTOCOLS):
        raise WeightsError(f"weights file {path} is not a PyTorch checkpoint (a file written by "
                           "torch.save): pass the .pt/.pth file of the trained model")
    return path


def read_checkpoint(path: Path | str) -> Any:
    """What a checkpoint file holds, loaded onto the CPU with weights_only=True."""
    import pickle

    import torch

    path = check_checkpoint_file(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "weights only" in str(exc).lower():
            raise WeightsError(
                f"weights file {path} holds Python objects besides tensors, which vinebench does "
                "not load (it reads checkpoints with weights_only=True): save the model's state "
                "dict instead, torch.save(model.state_dict(), PATH)") from None
        raise WeightsError(f"weights file {path} is damaged ({_first_line(exc)})") from None
    except Exception as exc:  # torch's readers fail in many types on a damaged file
        raise WeightsError(f"weights file {path} is damaged or not a PyTorch checkpoint "
                           f"({_first_line(exc)})") from None


def state_dict_of(checkpoint: Any, source: str) -> Mapping[str, Any]:
    """The state dict a checkpoint holds: itself, or the one under 'model', 'state_dict' or
    'model_state_dict'; the 'module.' prefix of a DataParallel model is dropped."""
    state = checkpoint
    if isinstance(state, Mapping):
        for key in ("model", "state_dict", "model_state_dict"):
            if key in state and isinstance(state[key], Mapping):
                state = state[key]
                break
    if not isinstance(state, Mapping):
        raise WeightsError(f"{source} holds a {type(state).__name__}, not a state dict")
    keys = list(state)
    if keys and all(isinstance(k, str) and k.startswith("module.") for k in keys):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
