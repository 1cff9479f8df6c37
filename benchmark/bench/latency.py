"""`vinebench bench latency --method M[,M2...] --points 2048,4096,...`: per-cloud embed latency.

Follows the seed's timing script (MinkUNeXt-VINE, grafica_inferencia.py): clouds of points drawn
uniformly in [4, 50) m on each axis, warm-up passes, then timed passes of one cloud each. Every row
gives the median and minimum over the timed passes of the whole embed() call (preprocessing,
voxelisation, network, descriptor back on the host), for one method at one cloud size.

Inputs (`--input`):
- `seed` (default): what the seed timed. The points are quantised in metres at the method's
  quantization_size (0.01), without the range filter or the centroid / scale normalisation; at
  that resolution almost every voxel is alone, so the sparse convolutions see no neighbours.
- `pipeline`: the method's own preprocessing, as `vinebench run` applies it (normalised by 60 m,
  0.6 m voxels); random volumes then fill the coarse levels densely, far more work per voxel.

Methods given together are timed side by side in one run; `vs_first` is each median over the first
method's. By default (`--order blocked`) each method runs its warm-up and timed passes in one block per
size, as a deployed network would run, with its weights warm in the caches; `--order interleaved`
runs every method once per timed pass instead, so that load changes on the machine hit them alike.
Learned networks run on their initial (seeded random) weights; latency does not depend on them.
"""

from __future__ import annotations

import time

import numpy as np

from vinebench.bench.common import add_output_options, report
from vinebench.errors import VinebenchError
from vinebench.methods.base import Learned
from vinebench.arguments import seed_int

INPUTS = ("seed", "pipeline")
ORDERS = ("blocked", "interleaved")


def register(sub) -> None:
    p = sub.add_parser("latency", help="per-cloud embed latency of learned methods (the seed's "
                                       "timing method)")
    p.add_argument("--method", required=True,
                   help="method name(s), comma-separated, e.g. minkunext_vine,minkunext")
    p.add_argument("--points", default="2048,4096,8192,16384,23000",
                   help="comma-separated cloud sizes (default %(default)s)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda[:N] (default %(default)s)")
    p.add_argument("--input", choices=INPUTS, default="seed",
                   help="seed: raw metres as the seed timed them; pipeline: the method's own "
                        "preprocessing (default %(default)s)")
    p.add_argument("--warmup", type=int, default=3, help="warm-up passes per size (default %(default)s)")
    p.add_argument("--repeats", type=int, default=10, help="timed passes per size (default %(default)s)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--order", choices=ORDERS, default="blocked",
                   help="blocked: all passes of one method, then the next; interleaved: every "
                        "method once per pass (default %(default)s)")
    p.add_argument("--seed", type=seed_int, default=0, help="random seed of the clouds")
    add_output_options(p, "latency")
    p.set_defaults(func=main)


def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise VinebenchError(f"--points {text!r}: give comma-separated integers") from None
    if not sizes or min(sizes) < 1:
        raise VinebenchError(f"--points {text!r}: give positive cloud sizes")
    return sizes


def random_clouds(n: int, points: int, seed: int) -> list[np.ndarray]:
    """Clouds of `points` points uniform in [4, 50) m on each axis, as the seed's timing script."""
    rng = np.random.default_rng([seed, points])
    return [rng.uniform(4.0, 50.0, (points, 3)).astype(np.float32) for _ in range(n)]


def build_for_timing(spec: str, device: str, input_kind: str, threads: int | None):
    """A method ready to time; learned networks run on their seeded initial weights."""
    from vinebench.methods import minkowski
    from vinebench.methods.learned import build_for_benchmark
    from vinebench.registry import resolve_method

    overrides: dict = {"device": device, "threads": threads}
    if input_kind == "seed" and resolve_method(spec).name in minkowski.ENTRIES:
        overrides.update(normalise=False, max_range=None)
    return build_for_benchmark(spec, **overrides)


def _device_label(method) -> str:
    if not isinstance(method, Learned):
        return "cpu"
    from vinebench.nn.runtime import device_name

    return device_name(method.device)


def _time_once(method, cloud: np.ndarray) -> float:
    t0 = time.perf_counter()
    method.embed([cloud])  # returns numpy: a CUDA run has finished when it returns
    return time.perf_counter() - t0


def measure(specs: list[str], sizes: list[int], device: str = "auto", input_kind: str = "seed",
            warmup: int = 3, repeats: int = 10, threads: int | None = None,
            seed: int = 0, order: str = "blocked") -> list[dict]:
    if repeats < 1 or warmup < 0:
        raise VinebenchError("--repeats must be at least 1 and --warmup at least 0")
    if order not in ORDERS:
        raise VinebenchError(f"--order {order!r}: use one of {', '.join(ORDERS)}")
    methods = {spec: build_for_timing(spec, device, input_kind, threads) for spec in specs}
    rows = []
    for points in sizes:
        clouds = random_clouds(repeats, points, seed)
        times: dict[str, list[float]] = {spec: [] for spec in specs}
        if order == "blocked":
            for spec, method in methods.items():
                for _ in range(warmup):
                    _time_once(method, clouds[0])
                times[spec] = [_time_once(method, cloud) for cloud in clouds]
        else:
            for spec, method in methods.items():
                for _ in range(warmup):
                    _time_once(method, clouds[0])
            for cloud in clouds:
                for spec, method in methods.items():
                    times[spec].append(_time_once(method, cloud))
        first = None
        for spec, method in methods.items():
            t = np.asarray(times[spec]) * 1e3
            voxels = (float(np.mean([len(method.voxelise(c)) for c in clouds]))
                      if hasattr(method, "voxelise") else float(points))
            med = float(np.median(t))
            first = med if first is None else first
            rows.append({"method": spec, "points": points, "voxels": int(round(voxels)),
                         "median_ms": round(med, 3), "min_ms": round(float(t.min()), 3),
                         "vs_first": round(med / first, 3), "device": _device_label(method),
                         "input": input_kind})
    return rows


def main(args) -> int:
    import torch

    specs = [s.strip() for s in args.method.split(",") if s.strip()]
    if not specs:
        raise VinebenchError("--method names no method")
    rows = measure(specs, parse_sizes(args.points), args.device, args.input, args.warmup,
                   args.repeats, args.threads, args.seed, args.order)
    extra = {"input": args.input, "order": args.order, "warmup": args.warmup, "repeats": args.repeats,
             "torch": torch.__version__, "threads": torch.get_num_threads()}
    report(args, "latency", rows, extra)
    return 0
