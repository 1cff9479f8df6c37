"""`vinebench bench embed --method M[,M2...]`: scans per second of methods' embedding of real scans.

The scans are those of one sensor of a dataset store (`--data STORE`, or the synthetic twin of
`--dataset` at `--preset`, the default TEMPO-VINE twin's Livox scans unless told otherwise),
`--scans` of them spread evenly over the sensor's table. Each method's time is split into
- read: reading the scans from the store and checking them (the checksum and clean_cloud),
- preprocess: the method's input step (`network_input`: filter, normalise, voxelise or sample),
- network: the network, or for a handcrafted method its descriptor, on those inputs
  (`embed_inputs`),
- other: the rest of the method's embed() (batching, copies).
A method without that split (`Staged`) counts all of embed() as network. `scans_per_s` is the
scans over read plus embed(). `bound_s` is the compute bound of the network part: the
floating-point operations of its matrix products and convolutions (counted by torch's
FlopCounterMode on the same inputs) at the speed a 2,048 x 2,048 float32 matmul reaches in the
same run; None for a method without a torch network. `unavoidable_s` is the part of the time the
method cannot avoid, each piece timed alone in the same run: the reading; for a torch network its
matrix products and convolutions, and the k-smallest selections (`topk`) of its exact neighbour
searches, replayed one by one on fresh tensors of the shapes and layouts the network gave them;
and for a method with library calls (`library_part`: FPFH's Open3D calls, LPD-Net's KD-tree
neighbour searches) those calls on its inputs. `unavoidable_share` is its share of the read plus
embed() time (None for a method with neither). Learned methods run on their seeded initial
weights (speed does not depend on them). OMP_WAIT_POLICY is PASSIVE unless set, as `vinebench run` embeds: OpenMP
threads that spin while they wait make embedding several times slower on a busy machine.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np

from vinebench.bench.common import add_output_options, report
from vinebench.options import add_data_options
from vinebench.errors import DataError, VinebenchError

MATMUL_SIZE = 2048


def register(sub) -> None:
    p = sub.add_parser("embed", help="scans per second of a method's embedding of a store's scans, "
                                     "split into read, preprocess, network and other")
    p.add_argument("--method", required=True, help="method name(s), comma-separated (name or name+variant)")
    add_data_options(p)
    p.add_argument("--dataset", default="tempo-vine",
                   help="dataset of the synthetic twin when --data is not given (default %(default)s)")
    p.add_argument("--sensor", default="livox", help="sensor whose scans are embedded (default %(default)s)")
    p.add_argument("--scans", type=int, default=64, help="scans embedded (default %(default)s)")
    add_output_options(p, "embed")
    p.set_defaults(func=main)


def random_scans(n: int, points: int, seed: int = 0) -> list[np.ndarray]:
    """Scans shaped like a vineyard LiDAR frame: points up to 60 m away, heights -2..3 m (for the
    benchmarks that time networks on synthetic inputs of a chosen size)."""
    rng = np.random.default_rng(seed)
    scans = []
    for _ in range(n):
        r = 60.0 * np.sqrt(rng.uniform(0.001, 1.0, points))
        a = rng.uniform(0, 2 * np.pi, points)
        z = rng.uniform(-2.0, 3.0, points)
        scans.append(np.c_[r * np.cos(a), r * np.sin(a), z, rng.uniform(0, 255, points)].astype(np.float32))
    return scans


def pick_rows(table, sensor: str, n: int, where: str) -> np.ndarray:
    """`n` table rows of `sensor`'s scans spread evenly over its rows (all when it has fewer)."""
    if n < 1:
        raise VinebenchError(f"--scans must be at least 1, not {n}")
    rows = np.flatnonzero(table["sensor"].to_numpy() == sensor)
    if len(rows) == 0:
        sensors = ", ".join(sorted(set(table["sensor"]))) or "none"
        raise DataError(f"{where} has no scans of sensor {sensor!r}; its sensors: {sensors}")
    if len(rows) <= n:
        return rows
    return rows[np.linspace(0, len(rows) - 1, n).round().astype(np.int64)]


def read_scans(store, rows: Sequence[int]) -> list[np.ndarray]:
    from vinebench.data.clouds import clean_cloud

    ids = store.table["scan_id"].to_numpy()
    return [clean_cloud(store.cloud(int(r)), f"scan {ids[r]} of {store.root}")[0] for r in rows]


def matmul_flops_per_s(repeats: int = 3) -> float:
    """Float32 operations per second of a MATMUL_SIZE square matmul on torch's CPU threads."""
    import torch

    a = torch.rand(MATMUL_SIZE, MATMUL_SIZE)
    out = torch.empty_like(a)
    torch.mm(a, a, out=out)
    best = min(_seconds(lambda: torch.mm(a, a, out=out)) for _ in range(repeats))
    return 2.0 * MATMUL_SIZE**3 / best


def network_flops(method, inputs: list) -> float | None:
    """Floating-point operations of the method's network on `inputs` (None without a torch one)."""
    if not hasattr(method, "net"):
        return None
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        method.embed_inputs(inputs)
    return float(counter.get_total_flops())


# The products as the dispatcher hands them over: in inference mode, before linear and matmul
# decompose into mm, addmm and bmm.
PRODUCTS = ("mm", "addmm", "bmm", "baddbmm", "matmul", "linear", "convolution", "conv1d", "conv2d",
            "conv3d")
# The selection of an exact k-nearest-neighbour search among scores the network computed (torch's
# top-k; a thresholded or partitioned selection was not faster on the CPU here).
SELECTIONS = ("topk",)


def recorded_products(method, inputs: list, ops: tuple[str, ...] = PRODUCTS) -> list:
    """(op, args, kwargs) of every call of `ops` (by default every matrix product and convolution)
    of the method's network on `inputs`, each tensor argument kept as (shape, stride, dtype)."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    def meta(a):
        if isinstance(a, torch.Tensor):
            return ("tensor", tuple(a.shape), tuple(a.stride()), a.dtype, a.device)
        return a

    class Recorder(TorchDispatchMode):
        def __init__(self):
            super().__init__()
            self.calls = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            if func.overloadpacket.__name__ in ops:
                self.calls.append((func, [meta(a) for a in args],
                                   {k: meta(v) for k, v in kwargs.items()}))
            return func(*args, **kwargs)

    with Recorder() as recorder:
        method.embed_inputs(inputs)
    return recorder.calls


def products_seconds(calls: list) -> float:
    """The time of the recorded products, each run alone on fresh random tensors of its shapes."""
    import torch

    def fresh(a):
        if isinstance(a, tuple) and a and a[0] == "tensor":
            _, shape, stride, dtype, device = a
            return torch.empty_strided(shape, stride, dtype=dtype, device=device).uniform_(-1, 1)
        return a

    total = 0.0
    with torch.inference_mode():
        for func, args, kwargs in calls:
            a, k = [fresh(x) for x in args], {n: fresh(v) for n, v in kwargs.items()}
            total += _seconds(lambda: func(*a, **k))
    return total


def unavoidable_seconds(method, inputs: list) -> float | None:
    """The method's unavoidable compute on `inputs` timed alone (see the module docstring), or
    None when it has neither a torch network nor library calls."""
    parts = []
    if hasattr(method, "library_part"):
        parts.append(_seconds(lambda: method.library_part(inputs)))
    if hasattr(method, "net"):
        parts.append(products_seconds(recorded_products(method, inputs, PRODUCTS + SELECTIONS)))
    return sum(parts) if parts else None


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def measure(method, store, rows: np.ndarray, flops_per_s: float) -> dict:
    """One method's timing on the store's scans `rows` (see the module docstring)."""
    from vinebench.methods.base import Staged

    method.embed(read_scans(store, rows[:2]))  # warm-up: imports, first allocations
    t0 = time.perf_counter()
    clouds = read_scans(store, rows)
    read_s = time.perf_counter() - t0
    embed_s = _seconds(lambda: method.embed(clouds))
    bound_s = floor_s = None
    if isinstance(method, Staged):
        t0 = time.perf_counter()
        inputs = [method.network_input(c) for c in clouds]
        preprocess_s = time.perf_counter() - t0
        network_s = _seconds(lambda: method.embed_inputs(inputs))
        flops = network_flops(method, inputs)
        bound_s = None if flops is None else flops / flops_per_s
        floor_s = unavoidable_seconds(method, inputs)
    else:
        preprocess_s, network_s = 0.0, embed_s
    n = len(rows)
    total_s = read_s + embed_s
    split = {"read": read_s, "preprocess": preprocess_s, "network": network_s,
             "other": max(0.0, embed_s - preprocess_s - network_s)}
    return {"scans": n, "points_per_scan": float(np.mean([len(c) for c in clouds])),
            "scans_per_s": n / total_s, "ms_per_scan": 1000 * total_s / n,
            "split": split, "bound_s": bound_s,
            "network_over_bound": None if not bound_s else network_s / bound_s,
            "unavoidable_s": None if floor_s is None else read_s + floor_s,
            "unavoidable_share": None if floor_s is None else (read_s + floor_s) / total_s}


def main(args) -> int:
    # the embedding as `vinebench run` does it, OpenMP threads waiting without spinning
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see vinebench.commands.train
    from vinebench.methods.base import device_of
    from vinebench.methods.learned import build_for_benchmark
    from vinebench.runner import open_data
    from vinebench.synth.presets import preset

    store = open_data(args.data, args.dataset, preset(args.preset), sensor=args.sensor)
    where = f"dataset store {store.root}"
    rows_of = pick_rows(store.table, args.sensor, args.scans, where)
    flops_per_s = matmul_flops_per_s()
    out = []
    for spec in [s.strip() for s in args.method.split(",") if s.strip()]:
        method = build_for_benchmark(spec)
        row = {"method": spec, **measure(method, store, rows_of, flops_per_s),
               "device": device_of(method)}
        out.append(row)
    flat = [{**{k: v for k, v in r.items() if k != "split"},
             **{f"{k}_s": v for k, v in r["split"].items()}} for r in out]
    report(args, "embed", out, {"store": str(store.root), "sensor": args.sensor,
                                "matmul_gflop_per_s": flops_per_s / 1e9,
                                "omp_wait_policy": os.environ["OMP_WAIT_POLICY"]}, table=flat)
    return 0
