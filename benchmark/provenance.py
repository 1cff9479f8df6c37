"""Where a result came from: versions, code revision, machine, seed and date."""

from __future__ import annotations

import platform
import subprocess
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from vinebench import __version__


def _version(package: str) -> str | None:
    try:
        return version(package)
    except PackageNotFoundError:
        return None


def git_state() -> dict:
    """Commit and dirty flag of the checkout vinebench runs from (None outside a checkout)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10)
        if commit.returncode != 0:
            return {"commit": None, "dirty": None}
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
        return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def torch_threads() -> int | None:
    """Torch's intra-op threads (they set the order of float sums, so a model trained with another
    count differs in its last bits and, through mined negatives, beyond); None without torch.
    Torch is imported to read them, so a record names them whether or not its method used torch."""
    try:
        import torch
    except ImportError:
        return None
    return torch.get_num_threads()


def cpu() -> str:
    """The processor: its model name and a digest of its instruction-set flags (Linux). numpy,
    OpenBLAS and torch choose their float kernels by these, so float results, and a training above
    all, can differ between two processors in their last bits and, through the training, beyond."""
    from vinebench.hashing import config_hash

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    found: dict[str, str] = {}
    for line in lines:
        key, _, value = line.partition(":")
        found.setdefault(key.strip(), value.strip())
    model = found.get("model name") or platform.processor() or platform.machine()
    flags = sorted(found.get("flags", "").split())
    return f"{model} (flags {config_hash(flags, 8)})" if flags else model


def provenance(device: str, seed: int) -> dict:
    return {
        "vinebench": __version__,
        "git": git_state(),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "torch": _version("torch"),
        "open3d": _version("open3d"),
        "platform": platform.platform(),
        "cpu": cpu(),
        "device": device,
        "torch_threads": torch_threads(),
        "seed": seed,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
