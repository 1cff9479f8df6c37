"""`vinebench bench train --method M[,M2...]`: training speed and memory of learned methods.

Each (method, batch size) is measured in a child process of its own, so that its peak resident
memory (getrusage's ru_maxrss) is its own: the child builds the method, makes a batch of random
vineyard-like scans (see `bench embed`) paired into positives (laid out as quadruplet tuples for
PointNetVLAD and LPD-Net, whose batch sizes are multiples of a tuple's 22 clouds), runs `--steps` training steps of
multistage backprop (chunks of `--chunk` clouds) with Adam after one warm-up step, and reports
- clouds_per_s: batch clouds trained per second (each cloud is embedded twice: once without and
  once with gradients, as multistage backprop does);
- rss_base_mb: resident memory once the method and its optimiser exist, before the first step;
- rss_peak_mb and train_mb = peak - base: what training the batch added.
With multistage backprop only one chunk's graph exists at a time, so train_mb stays about flat as
the batch grows (`--batch-sizes 16,64`); the descriptors and the loss are the only parts that grow.
CPU only; OMP_WAIT_POLICY is PASSIVE unless set (see `vinebench train`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from vinebench.bench.common import add_output_options, report
from vinebench.errors import VinebenchError
from vinebench.registry import resolve_method


def register(sub) -> None:
    p = sub.add_parser("train", help="training clouds per second and peak memory of learned methods")
    p.add_argument("--method", required=True, help="method name(s), comma-separated")
    p.add_argument("--batch-sizes", default="16,64",
                   help="comma-separated batch sizes, even (default %(default)s)")
    p.add_argument("--chunk", type=int, default=8, help="clouds per chunk (default %(default)s)")
    p.add_argument("--points", type=int, default=8192, help="points per scan (default %(default)s)")
    p.add_argument("--steps", type=int, default=2, help="timed steps (default %(default)s)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    add_output_options(p, "train")
    p.set_defaults(func=main)


def parse_batches(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise VinebenchError(f"--batch-sizes {text!r}: give comma-separated even numbers") from None
    if not sizes or any(b < 4 or b % 2 for b in sizes):
        raise VinebenchError(f"--batch-sizes {text!r}: give even numbers of at least 4")
    return sizes


def measure(spec: str, batch: int, chunk: int, points: int, steps: int,
            threads: int | None) -> dict:
    """One (method, batch) measurement in this process (the child)."""
    import resource

    import numpy as np
    import torch

    from vinebench.bench.embed import random_scans
    from vinebench.train.cells import trainable_method
    from vinebench.methods.training import LossOptions
    from vinebench.train.multistage import multistage_step
    from vinebench.train.recipes import recipe
    from vinebench.train.sampler import chunk_slices

    if threads:
        torch.set_num_threads(threads)
    method = trainable_method(spec, "cpu")
    module = method.training_module().train()
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-3, weight_decay=1e-4)
    loss_fn = method.training_loss(LossOptions(), recipe("cpu").plan(spec).settings.quadruplets)
    scans = random_scans(batch, points, seed=1)
    scans[1::2] = [s + np.float32(0.05) for s in scans[0::2]]  # each odd scan repeats its pair
    pos = torch.zeros(batch, batch, dtype=torch.bool)
    idx = torch.arange(0, batch, 2)
    pos[idx, idx + 1] = pos[idx + 1, idx] = True
    neg = ~pos & ~torch.eye(batch, dtype=torch.bool)
    slices = chunk_slices(batch, chunk)
    voxelise = getattr(method, "voxelise", None)  # the sparse networks'; the point ones take points
    voxels = float(np.mean([len(voxelise(s)) for s in scans])) if voxelise else None

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        multistage_step(module, module, lambda j: method.training_batch(scans[slices[j]]), slices,
                        loss_fn, pos, neg)
        optimizer.step()

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    seconds = (time.perf_counter() - t0) / steps
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"method": spec, "batch": batch, "chunk": chunk, "points": points,
            "voxels": None if voxels is None else int(round(voxels)), "s_per_step": round(seconds, 3),
            "clouds_per_s": round(batch / seconds, 3), "rss_base_mb": round(base, 1),
            "rss_peak_mb": round(peak, 1), "train_mb": round(peak - base, 1),
            "threads": torch.get_num_threads()}


def main(args) -> int:
    specs = [s.strip() for s in args.method.split(",") if s.strip()]
    if not specs:
        raise VinebenchError("--method names no method")
    if args.chunk < 1 or args.steps < 1:
        raise VinebenchError("--chunk and --steps must be at least 1")
    from vinebench.train.recipes import recipe

    for spec in specs:
        method = resolve_method(spec)
        if not method.learned:
            raise VinebenchError(f"method {method.name!r} is {method.meta.kind}: bench train "
                                 "times learned methods")
        tuples = recipe("cpu").plan(spec).settings.quadruplets
        if tuples is not None and any(b % tuples.size for b in parse_batches(args.batch_sizes)):
            raise VinebenchError(f"{spec} trains on tuples of {tuples.size} clouds: give "
                                 f"--batch-sizes in multiples of {tuples.size} (e.g. "
                                 f"{tuples.size},{4 * tuples.size})")
    env = {**os.environ}
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    rows = []
    for spec in specs:
        for batch in parse_batches(args.batch_sizes):
            job = json.dumps([spec, batch, args.chunk, args.points, args.steps, args.threads], allow_nan=False)
            done = subprocess.run([sys.executable, "-m", "vinebench.bench.train", job], env=env,
                                  capture_output=True, text=True)
            if done.returncode != 0:
                last = (done.stderr.strip().splitlines() or ["no output"])[-1]
                raise VinebenchError(f"bench train of {spec} at batch {batch} failed: {last}")
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    report(args, "train", rows, {"omp_wait_policy": env["OMP_WAIT_POLICY"]})
    return 0


if __name__ == "__main__":
    print(json.dumps(measure(*json.loads(sys.argv[1])), allow_nan=False))
