"""`vinebench bench embed --method M[,M2...]`: scans per second of methods' embed(), side by side."""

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


def main(args) -> int:
    from vinebench.registry import build_method

    scans = random_scans(args.scans, args.points)
    rows = []
    for spec in [s.strip() for s in args.method.split(",") if s.strip()]:
        method = build_method(spec)
        method.embed(scans[:2])  # warm-up
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            method.embed(scans)
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        rows.append({"method": spec, "points": args.points, "scans": args.scans,
                     "scans_per_s": args.scans / med, "ms_per_scan": 1000 * med / args.scans,
                     "device": str(getattr(method, "device", "cpu"))})
    report(args, "embed", rows)
    return 0
