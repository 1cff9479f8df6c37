"""Process settings that make the engine fast on CPU: devices, threads, and memory reuse.

Sparse networks allocate and free many large feature matrices per cloud. glibc serves allocations
above its mmap threshold (at most 32 MiB) with fresh mmap'd pages and unmaps them on free, so every
such matrix is page-faulted in again: on a 2-core machine that costs as much as the convolutions
themselves. `retain_freed_memory()` tells glibc to serve them from its heap and to keep freed memory
for reuse (M_MMAP_MAX = 0, a high M_TRIM_THRESHOLD); the process then keeps its peak memory after a
large batch. It is a no-op where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import torch

from vinebench.errors import VinebenchError

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_retained = False


def retain_freed_memory() -> bool:
    """Keep freed heap memory for reuse (glibc only); True when the setting is in effect."""
    global _retained
    if _retained:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = mallopt(_M_MMAP_MAX, 0) == 1
    ok = mallopt(_M_TRIM_THRESHOLD, 1 << 30) == 1 and ok
    _retained = ok
    return ok


def resolve_device(name: str | None) -> torch.device:
    """'auto' (CUDA when available, else CPU), 'cpu', 'cuda' or 'cuda:N' as a torch.device."""
    name = (name or "auto").strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise VinebenchError(f"unknown device {name!r}: use auto, cpu or cuda[:N]") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise VinebenchError(f"device {name!r} was asked for, but this torch build "
                             f"({torch.__version__}) sees no CUDA GPU; use --device cpu or auto")
    if device.type not in ("cpu", "cuda"):
        raise VinebenchError(f"device {name!r} is not supported: use auto, cpu or cuda[:N]")
    return device


def device_name(device: torch.device) -> str:
    """'cpu (N threads)' or the CUDA card's name, for benchmark rows and records."""
    if device.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(device)})"
    return f"cpu ({torch.get_num_threads()} threads)"


def prepare(device: torch.device, threads: int | None = None, retain_memory: bool = True) -> None:
    """Settings for running networks on `device`: thread count and (CPU) memory reuse."""
    if threads:
        torch.set_num_threads(int(threads))
    if device.type == "cpu" and retain_memory:
        retain_freed_memory()


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
