"""`vinebench bench ingest`: scans per second of `data ingest` on MCAP bags of Livox CustomMsg scans.

Writes ROS 2 MCAP bags of N scans of 20,000-point livox_ros_driver2/CustomMsg at 10 Hz plus NavSatFix
at 5 Hz along a straight 1 m/s track (the TEMPO-VINE layout), then ingests each in a fresh process
and reports scans read per second and the process's peak resident memory, which should not grow
with the bag's size; then reads every stored scan back, checked against its checksum and not,
side by side.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vinebench.bench.common import add_output_options, report

TARGET_SCANS_PER_S = 100.0


def register(sub) -> None:
    p = sub.add_parser("ingest", help="scans/s of `data ingest` on an MCAP bag of Livox scans",
                       description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--scans", default="300,1200",
                   help="bag sizes in scans, comma-separated (default: %(default)s)")
    p.add_argument("--points", type=int, default=20000, help="points per scan (default: 20000)")
    p.add_argument("--workdir", type=Path, default=None,
                   help="folder for the bags and stores (default: a temporary one, removed)")
    add_output_options(p, "ingest")
    p.set_defaults(func=run)


def write_bench_bag(path: Path, scans: int, points: int, seed: int = 0) -> float:
    """An MCAP bag of `scans` Livox CustomMsg scans and NavSatFix; returns its size in MB."""
    from vinebench.data import livox
    from vinebench.data.bagwriter import TOPICS, BagWriter
    from vinebench.data.gnss import utm_to_latlon

    rng = np.random.default_rng(seed)
    base = livox.points_array(rng.uniform(-30, 30, points), rng.uniform(-30, 30, points),
                              rng.uniform(-1, 5, points), rng.integers(0, 256, points),
                              np.arange(points, dtype=np.uint32) * 5, np.zeros(points),
                              rng.integers(0, 4, points))
    t0 = 1_700_000_000 * 10**9
    e0, n0 = 405150.0, 5025000.0
    with BagWriter(path, "mcap") as w:
        for i in range(scans):
            t = t0 + i * 100_000_000  # 10 Hz
            if i % 2 == 0:  # 5 Hz fixes, robot at 1 m/s northwards
                lat, lon = utm_to_latlon(e0, n0 + i * 0.1, 32)
                w.write_navsatfix(TOPICS["gnss-tempo-vine"], t, float(lat), float(lon))
            pts = base.copy()
            pts["x"] += np.float32(i * 1e-3)
            w.write_livox(TOPICS["livox"], t + 1_000_000, pts)
        lat, lon = utm_to_latlon(e0, n0 + scans * 0.1, 32)
        w.write_navsatfix(TOPICS["gnss-tempo-vine"], t0 + scans * 100_000_000, float(lat),
                          float(lon))
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6


def peak_rss_kb() -> int:
    """Peak resident memory of this process in KiB: VmHWM (Linux; unlike ru_maxrss it does not
    carry the parent's peak across fork and exec), else ru_maxrss."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak // 1024 if sys.platform == "darwin" else peak


def child(argv: list[str] | None = None) -> None:
    """Run in a fresh process: ingest one bag, print JSON timing and peak RSS."""
    from vinebench.data.ingest import ingest

    args = argv if argv is not None else sys.argv[1:]
    bag, out, step = args[0], args[1], float(args[2]) if len(args) > 2 else None
    from vinebench.data.store import DatasetStore

    t = time.perf_counter()
    rep = ingest([Path(bag)], "tempo-vine", "livox", Path(out), step=step, quiet=True)
    seconds = time.perf_counter() - t
    peak_kb = peak_rss_kb()
    src = rep.sources[0]
    read_s = {}
    for verify in (True, False, True, False):
        store = DatasetStore.open(out, verify=verify)
        t = time.perf_counter()
        for row in range(len(store.table)):
            store.cloud(row)
        read_s.setdefault(verify, []).append(time.perf_counter() - t)
    print(json.dumps({"seconds": seconds, "scans_read": src.scans_read,
                      "scans_kept": src.scans_kept, "points_kept": src.points_kept,
                      "peak_rss_mb": peak_kb / 1024, "read_verified_s": min(read_s[True]),
                      "read_unverified_s": min(read_s[False])}, allow_nan=False))


def _ingest_in_child(bag: Path, store: Path, step: float | None) -> dict:
    from vinebench.errors import VinebenchError

    code = "import sys; from vinebench.bench.ingest import child; child(sys.argv[1:])"
    argv = [sys.executable, "-c", code, str(bag), str(store)] + ([str(step)] if step else [])
    proc = subprocess.run(argv, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        raise VinebenchError(f"the ingest of {bag} failed: {' '.join(tail)}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(args: argparse.Namespace) -> int:
    from vinebench.errors import VinebenchError

    try:
        sizes = [int(s) for s in str(args.scans).split(",") if s.strip()]
    except ValueError:
        raise VinebenchError(f"--scans {args.scans!r} must be comma-separated numbers") from None
    if not sizes or min(sizes) < 10:
        raise VinebenchError("--scans needs bag sizes of at least 10 scans")
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="vinebench-bench-"))
    rows = []
    try:
        for n in sizes:
            bag = work / f"size-{n}" / "trellis" / "run1"
            if bag.parent.parent.exists():
                shutil.rmtree(bag.parent.parent)
            bag.parent.mkdir(parents=True)
            t = time.perf_counter()
            mb = write_bench_bag(bag, n, args.points)
            write_s = time.perf_counter() - t
            # 1 m sampling (the TEMPO-VINE default: about one scan in ten decoded), and, for the
            # largest bag, every fix sampled (5 Hz fixes, 10 Hz scans: half the clouds decoded).
            steps = [("1 m", None)] + ([("every fix", 0.01)] if n == max(sizes) else [])
            for label, step in steps:
                store = bag.parent.parent / f"store-{label.replace(' ', '-')}"
                res = _ingest_in_child(bag, store, step)
                rate = res["scans_read"] / res["seconds"]
                rows.append({"scans_in_bag": n, "points_per_scan": args.points,
                             "bag_mb": round(mb, 1), "write_s": round(write_s, 2),
                             "sampling": label, "ingest_s": round(res["seconds"], 3),
                             "scans_per_s": round(rate, 1), "scans_kept": res["scans_kept"],
                             "peak_rss_mb": round(res["peak_rss_mb"], 1),
                             "meets_target": bool(rate >= TARGET_SCANS_PER_S),
                             "read_verified_scans_per_s": round(
                                 res["scans_kept"] / res["read_verified_s"], 1),
                             "read_unverified_scans_per_s": round(
                                 res["scans_kept"] / res["read_unverified_s"], 1)})
                shutil.rmtree(store, ignore_errors=True)
    finally:
        if not args.workdir:
            shutil.rmtree(work, ignore_errors=True)
    report(args, "ingest", rows, {"target_scans_per_s": TARGET_SCANS_PER_S,
                                  "container": "ROS 2 MCAP", "message": "livox_ros_driver2/CustomMsg"})
    return 0
