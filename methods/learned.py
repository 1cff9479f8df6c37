"""What every learned method shares: device and batch settings, seeded initial weights, checkpoints.

`LearnedMethod` holds one torch network (`self.net`) and its weights: `state_dict()`,
`load_state_dict()` and `load_weights(path)` check a checkpoint against the network before loading
anything and name the first parameter that does not fit; `weights_hash` identifies what was loaded.
A learned method refuses to embed until weights are loaded, unless `allow_untrained` is set (the
benchmarks time networks on their seeded initial weights).

This module imports torch only inside functions: the method entries import it when listing methods.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from vinebench.checkpoints import WeightsError, read_checkpoint, state_dict_of
from vinebench.errors import VinebenchError
from vinebench.methods.base import Method, MethodMeta

__all__ = ["LearnedMethod", "UntrainedError", "WeightsError", "build_for_benchmark", "fit_state",
           "state_hash"]


RUNTIME_KEYS = ("device", "batch_size", "threads")  # where and how fast a network runs


class UntrainedError(VinebenchError):
    """A learned method asked to embed before any weights were loaded."""


class LearnedMethod:
    """A torch network behind the Method interface.

    `config` keys read here: device ('auto' = CUDA when available, else CPU), batch_size (clouds
    per forward pass) and threads (torch CPU threads; None leaves torch's default). `build_net()`
    makes the network; it runs under a fixed seed, so untrained networks are reproducible.
    """

    def __init__(self, meta: MethodMeta, config: Mapping[str, Any], build_net: Callable[[], Any],
                 *, allow_untrained: bool = False):
        import torch

        from vinebench.nn.runtime import prepare, resolve_device

        self.meta = meta
        self.config = dict(config)
        self.device = resolve_device(self.config.get("device", "auto"))
        batch = self.config.get("batch_size", 8)
        if not isinstance(batch, int) or isinstance(batch, bool) or batch < 1:
            raise VinebenchError(f"{meta.name}: batch_size must be a positive integer, not {batch!r}")
        self.batch_size = batch
        prepare(self.device, self.config.get("threads"))
        self._build_net = build_net
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            self.net = build_net()
        self.net.to(self.device).eval()
        self.weights_hash: str | None = None
        self.weights_path: Path | None = None
        self.allow_untrained = allow_untrained

    def require_weights(self) -> None:
        if self.weights_hash is None and not self.allow_untrained:
            raise UntrainedError(f"method {self.meta.name} has no trained weights: pass --weights "
                                 f"PATH, or train it with `vinebench train --method "
                                 f"{self.meta.name} --protocol P`")

    # ---- what the trainer needs of every learned method (vinebench.methods.base.Trainable) ------
    @property
    def network(self):
        return self.net

    def initialise(self, seed: int) -> None:
        """A freshly initialised network, its weights drawn from `seed` (torch's global random
        state is left as it was)."""
        import torch

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            net = self._build_net()
        self.net = net.to(self.device).eval()
        self.weights_hash = None
        self.weights_path = None

    def model_config(self) -> dict[str, Any]:
        """The settings that decide the trained model (not where or how fast it runs)."""
        return {k: v for k, v in self.config.items() if k not in RUNTIME_KEYS}

    # ---- weights -----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return self.net.state_dict()

    def load_state_dict(self, state: Mapping[str, Any], source: str = "the state dict") -> None:
        """Load a state dict; a missing, unexpected or mis-shaped parameter is named in the error.

        Nothing is loaded unless every parameter fits. Afterwards `weights_hash` is a hash of the
        loaded tensors.
        """
        fitted = fit_state(self.net.state_dict(), state_dict_of(state, source), self.meta.name,
                           source)
        self.net.load_state_dict(fitted, strict=True)
        self.net.eval()
        self.weights_hash = state_hash(fitted)

    def load_weights(self, path: Path | str) -> None:
        """Load a checkpoint file (torch.load with weights_only=True): a raw state dict, or a dict
        holding one under 'model', 'state_dict' or 'model_state_dict'. `weights_hash` becomes the
        file's hash."""
        from vinebench.hashing import file_hash

        path = Path(path)
        self.load_state_dict(read_checkpoint(path), source=f"weights file {path}")
        self.weights_hash = file_hash(path)
        self.weights_path = path


def fit_state(own: Mapping[str, Any], state: Mapping[str, Any], name: str,
              source: str) -> dict[str, Any]:
    """`state` checked against the network's own state dict `own`, in `own`'s order.

    A tensor whose shape differs from the network's only by axes of size 1 is reshaped (MinkowskiEngine
    stores a 1x1x1 kernel as (1, C_in, C_out)); any other difference raises WeightsError naming the
    first parameter that does not fit.
    """
    fitted = {}
    for key, tensor in own.items():
        if key not in state:
            raise WeightsError(f"{source} does not fit {name}: missing parameter "
                               f"{key!r} (shape {tuple(tensor.shape)})")
        value = state[key]
        if not hasattr(value, "shape") or not hasattr(value, "reshape"):
            raise WeightsError(f"{source} does not fit {name}: {key!r} is a "
                               f"{type(value).__name__}, not a tensor")
        if tuple(value.shape) != tuple(tensor.shape):
            if _squeezable(value.shape, tensor.shape):
                value = value.reshape(tensor.shape)
            else:
                raise WeightsError(
                    f"{source} does not fit {name}: parameter {key!r} has shape "
                    f"{tuple(value.shape)} in the checkpoint, {tuple(tensor.shape)} in the network")
        fitted[key] = value
    extra = [k for k in state if k not in own]
    if extra:
        more = f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""
        raise WeightsError(f"{source} does not fit {name}: unexpected parameter {extra[0]!r}{more}")
    return fitted


def _squeezable(a, b) -> bool:
    """Shapes that differ only by axes of size 1."""
    return [d for d in a if d != 1] == [d for d in b if d != 1]


def state_hash(state: Mapping[str, Any]) -> str:
    import hashlib

    import torch

    h = hashlib.sha256()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}{t.dtype}{tuple(state[name].shape)}".encode())
        h.update(t.view(dtype=torch.uint8).numpy().tobytes())
    return h.hexdigest()[:32]


def build_for_benchmark(spec: str, **overrides: Any) -> Method:
    """The registered method 'name[+variant]' with `overrides`, ready to time: a learned method
    embeds with its seeded initial weights (benchmark speed does not depend on them).

    Overrides a method has no setting for are left out (a handcrafted method has no device).
    """
    from vinebench.registry import resolve_method

    resolved = resolve_method(spec).with_config(known_only=True, **overrides)
    method = resolved.build()
    if resolved.learned:
        if not isinstance(method, LearnedMethod):
            raise VinebenchError(f"{resolved.name!r} is learned and cannot run without its weights; "
                                 f"benchmarks time vinebench's own learned methods untrained")
        method.allow_untrained = True
    return method
