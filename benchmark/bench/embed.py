"""`vinebench bench embed --method M[,M2...]`: scans per second of methods' embed(), side by side.

Learned methods run on their seeded initial weights (speed does not depend on them). For a learned
method the row also gives `input_ms_per_scan`, the time of its input step alone (`network_input`:
the voxels of the Minkowski family; the 4,096 points of PointNetVLAD, and LPD-Net's points with
their local features), so the network's share is the difference.
"""

from __future__ import annotations

import time

import numpy as np

from vinebench.bench.common import add_output_options, report


def register(sub) -> None:
    p = sub.add_parser("embed", help="scans per second of a method's embed() on random scans")
    p.add_argument("--method", required=True, help="method name(s), comma-separated (name or name+variant)")
    p.add_argument("--points", type=int, default=30_000, help="points per scan (default %(default)s)")
    p.add_argument("--scans", type=int, default=100, help="scans per timed pass (default %(default)s)")
    p.add_argument("--repeats", type=int, default=3)
    add_output_options(p, "embed")
    p.set_defaults(func=main)


def random_scans(n: int, points: int, seed: int = 0) -> list[np.ndarray]:
    """Scans shaped like a vineyard LiDAR frame: points up to 60 m away, heights -2..3 m."""
    rng = np.random.default_rng(seed)
    scans = []
    for _ in range(n):
        r = 60.0 * np.sqrt(rng.uniform(0.001, 1.0, points))
        a = rng.uniform(0, 2 * np.pi, points)
        z = rng.uniform(-2.0, 3.0, points)
        scans.append(np.c_[r * np.cos(a), r * np.sin(a), z, rng.uniform(0, 255, points)].astype(np.float32))
    return scans


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(args) -> int:
    from vinebench.methods.base import device_of
    from vinebench.methods.learned import build_for_benchmark

    scans = random_scans(args.scans, args.points)
    rows = []
    for spec in [s.strip() for s in args.method.split(",") if s.strip()]:
        method = build_for_benchmark(spec)
        method.embed(scans[:2])  # warm-up
        med = _median_s(lambda: method.embed(scans), args.repeats)
        row = {"method": spec, "points": args.points, "scans": args.scans,
               "scans_per_s": args.scans / med, "ms_per_scan": 1000 * med / args.scans}
        step = getattr(method, "network_input", None)
        row["input_ms_per_scan"] = None if step is None else (
            1000 * _median_s(lambda: [step(s) for s in scans], args.repeats) / args.scans)
        row["device"] = device_of(method)
        rows.append(row)
    report(args, "embed", rows)
    return 0
