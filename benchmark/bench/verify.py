"""`vinebench bench verify`: what verified reads cost, side by side with unverified ones.

On one store (the synthetic twin of the protocol's dataset unless --data is given): the time to
open the store (the index checked against its fingerprint, every scan file against its size), to
read every scan the protocol uses with and without checking each against its checksum, and a
whole `vinebench run` of one cell (descriptor cache off) with and without the checks; rounds
alternate the two so that both see the same machine. MB/s counts the points as the store holds them
(16 bytes a point in schema 1, 8 in schema 2).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from vinebench.bench.common import add_output_options, report


def register(sub) -> None:
    from vinebench.options import add_data_options

    p = sub.add_parser("verify", help="the cost of checking every scan read against its checksum",
                       description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--method", default="scan_context", help="method of the timed run "
                                                            "(default: %(default)s)")
    p.add_argument("--protocol", default="tempo_livox_zones", help="protocol of the timed run "
                                                                   "(default: %(default)s)")
    add_data_options(p)
    p.add_argument("--repeats", type=int, default=3, help="rounds (default: %(default)s)")
    add_output_options(p, "verify")
    p.set_defaults(func=main)


def _read_all(store, rows: np.ndarray) -> float:
    t0 = time.perf_counter()
    for row in rows:
        store.cloud(int(row))
    return time.perf_counter() - t0


def main(args) -> int:
    from vinebench.data.store import DatasetStore, scan_format
    from vinebench.errors import VinebenchError
    from vinebench.registry import protocol, resolve_method
    from vinebench.embedding import store_rows
    from vinebench.runner import RunOptions, open_data, run
    from vinebench.synth.presets import preset

    if args.repeats < 1:
        raise VinebenchError("--repeats must be at least 1")
    resolve_method(args.method)  # an unknown name before the twin is built
    proto = protocol(args.protocol)
    store = open_data(args.data, proto.dataset, preset(args.preset), sensor=proto.sensor)
    table = proto.select(store.table)
    rows = store_rows(store, table["scan_id"].to_numpy())
    times: dict[str, list[float]] = {k: [] for k in (
        "open_s", "read_verified_s", "read_unverified_s", "run_verified_s", "run_unverified_s")}
    work = Path(tempfile.mkdtemp(prefix="vinebench-bench-verify-"))
    try:
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            DatasetStore.open(store.root)
            times["open_s"].append(time.perf_counter() - t0)
            for verify in (True, False):
                label = "verified" if verify else "unverified"
                reader = DatasetStore.open(store.root, verify=verify)
                times[f"read_{label}_s"].append(_read_all(reader, rows))
                out = run(RunOptions(method=args.method, protocol=args.protocol,
                                     data=store.root, out=work / label, overwrite="always",
                                     quiet=True, cache=False, verify=verify))
                times[f"run_{label}_s"].append(out.record["timings"]["total_s"])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    med = {k: float(np.median(v)) for k, v in times.items()}
    n = len(rows)
    mb = int(table["count"].sum()) * scan_format(store.schema).point_bytes / 1e6
    rows_out = [
        {"step": "open the store", "scans": len(store.table), "median_s": round(med["open_s"], 4)},
        {"step": "read every scan, verified", "scans": n, "median_s": round(med["read_verified_s"], 3),
         "scans_per_s": round(n / med["read_verified_s"], 1),
         "mb_per_s": round(mb / med["read_verified_s"], 1)},
        {"step": "read every scan, unverified", "scans": n,
         "median_s": round(med["read_unverified_s"], 3),
         "scans_per_s": round(n / med["read_unverified_s"], 1),
         "mb_per_s": round(mb / med["read_unverified_s"], 1)},
        {"step": f"run {args.method} on {args.protocol}, verified", "scans": n,
         "median_s": round(med["run_verified_s"], 2)},
        {"step": f"run {args.method} on {args.protocol}, unverified", "scans": n,
         "median_s": round(med["run_unverified_s"], 2)},
    ]
    report(args, "verify", rows_out, {
        "store": str(store.root), "fingerprint": store.fingerprint, "schema": store.schema,
        "mb_read": round(mb, 1), "repeats": args.repeats,
        "read_overhead": round(med["read_verified_s"] / med["read_unverified_s"], 3),
        "run_overhead": round(med["run_verified_s"] / med["run_unverified_s"], 3)})
    print(f"verification costs x{med['read_verified_s'] / med['read_unverified_s']:.2f} on reads, "
          f"x{med['run_verified_s'] / med['run_unverified_s']:.3f} on the whole run")
    return 0
