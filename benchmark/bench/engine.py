"""`vinebench bench engine`: each sparse convolution of a network against its bare matrix products.

For every convolution of one forward pass (default: MinkUNeXt-VINE on one random 8,192-point cloud,
see `bench latency` for the inputs), the row gives
- conv_ms: the engine's convolution (gathers, products, scatter-adds along its cached kernel map),
- matmul_ms: the same matrix products on inputs already laid out contiguously, written into a
  preallocated output, without gather or scatter: the engine's lower bound,
- ratio = conv_ms / matmul_ms (1.0 = no overhead), and map_ms: building the kernel map from scratch
  (once per cloud, shared by every layer at that stride and kernel size; 0 for 1x1x1 products).
The last row sums the layers.
"""

from __future__ import annotations

import time

import numpy as np

from vinebench.bench.common import add_output_options, report
from vinebench.errors import VinebenchError


def register(sub) -> None:
    p = sub.add_parser("engine", help="time of each sparse convolution against its bare matmuls")
    p.add_argument("--method", default="minkunext_vine",
                   help="minkunext, minkunext_vine or minkloc3dv2 (default %(default)s)")
    p.add_argument("--points", type=int, default=8192, help="points in the cloud (default %(default)s)")
    p.add_argument("--input", choices=("seed", "pipeline"), default="seed",
                   help="as in `bench latency` (default %(default)s)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto (default %(default)s)")
    p.add_argument("--repeats", type=int, default=10, help="timed calls per layer (default %(default)s)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    add_output_options(p, "engine")
    p.set_defaults(func=main)


def _best(fn, repeats: int, sync) -> float:
    fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def measure(method: str = "minkunext_vine", points: int = 8192, input_kind: str = "seed",
            device: str = "cpu", repeats: int = 10, threads: int | None = None) -> list[dict]:
    import torch

    from vinebench.bench.latency import build_for_timing, random_clouds
    from vinebench.registry import parse_method_spec
    from vinebench.methods import minkowski
    from vinebench.nn import Convolution, ConvolutionTranspose, SparseTensor
    from vinebench.nn.coords import CoordinateManager
    from vinebench.nn.functional import sparse_conv
    from vinebench.nn.runtime import synchronize

    if parse_method_spec(method)[0] not in minkowski.ENTRIES:
        raise VinebenchError(f"bench engine times the sparse networks: "
                             f"{', '.join(sorted(minkowski.ENTRIES))}, not {method!r}")
    m = build_for_timing(method, device, input_kind, threads)
    voxels = m.voxelise(random_clouds(1, points, 0)[0])
    dev = m.device
    sync = lambda: synchronize(dev)  # noqa: E731

    calls = []

    def hook(module, inputs, output):
        calls.append((module, inputs[0]))

    names = {mod: name for name, mod in m.net.named_modules()}
    handles = [mod.register_forward_hook(hook) for mod in names
               if isinstance(mod, (Convolution, ConvolutionTranspose))]
    with torch.inference_mode():
        x = SparseTensor.from_voxels([voxels], device=dev)
        m.net(x)
    for h in handles:
        h.remove()

    rows = []
    with torch.inference_mode():
        for module, inp in calls:
            feats = inp.features
            kernel = module.kernel
            if module.use_mm:
                kmap, map_ms = None, 0.0
                conv = lambda: feats.mm(kernel)  # noqa: E731
                n_out, pairs = len(inp), len(inp)
            else:
                kmap, _ = module._kernel_map(inp)
                conv = lambda: sparse_conv(feats, kernel, kmap)  # noqa: E731
                n_out, pairs = kmap.n_out, kmap.pairs
                map_ms = _map_time(CoordinateManager, inp, module, repeats, sync)
            matmul = _bare_products(feats, kernel, kmap)
            conv_ms = _best(conv, repeats, sync)
            mm_ms = _best(matmul, repeats, sync)
            rows.append({"layer": names[module], "kernel": module.kernel_size,
                         "stride": module.stride, "transposed": module.transposed,
                         "channels": f"{module.in_channels}->{module.out_channels}",
                         "voxels_in": len(inp), "voxels_out": n_out, "pairs": pairs,
                         "conv_ms": round(conv_ms, 3), "matmul_ms": round(mm_ms, 3),
                         "ratio": round(conv_ms / mm_ms, 3) if mm_ms > 0 else None,
                         "map_ms": round(map_ms, 3)})
    total_conv = sum(r["conv_ms"] for r in rows)
    total_mm = sum(r["matmul_ms"] for r in rows)
    maps_seen = {}
    for r, (module, inp) in zip(rows, calls):
        if not module.use_mm:
            maps_seen[(inp.stride, module.stride, module.kernel_size, module.transposed)] = r["map_ms"]
    rows.append({"layer": "total", "kernel": "", "stride": "", "transposed": "", "channels": "",
                 "voxels_in": len(voxels), "voxels_out": "", "pairs": sum(r["pairs"] for r in rows),
                 "conv_ms": round(total_conv, 3), "matmul_ms": round(total_mm, 3),
                 "ratio": round(total_conv / total_mm, 3) if total_mm else None,
                 "map_ms": round(sum(maps_seen.values()), 3)})
    return rows


def _bare_products(feats, kernel, kmap):
    """The convolution's matrix products on contiguous inputs, into preallocated outputs."""
    import torch

    if kmap is None:
        out = torch.empty(feats.shape[0], kernel.shape[-1], dtype=feats.dtype, device=feats.device)
        return lambda: torch.mm(feats, kernel, out=out)
    jobs = []
    if kmap.identity is not None:
        jobs.append((feats, kernel[kmap.identity],
                     torch.empty(feats.shape[0], kernel.shape[2], dtype=feats.dtype,
                                 device=feats.device)))
    for k, s, e in kmap.segments:
        a = feats.index_select(0, kmap.in_index[s:e]).contiguous()
        jobs.append((a, kernel[k], torch.empty(e - s, kernel.shape[2], dtype=feats.dtype,
                                               device=feats.device)))

    def run():
        for a, w, o in jobs:
            torch.mm(a, w, out=o)

    return run


def _map_time(manager_cls, inp, module, repeats: int, sync) -> float:
    """Time to build this layer's kernel map from scratch on a fresh manager with the same sets."""
    src = inp.manager
    base = src._sets[src.input_stride]
    strides = sorted(src._sets)

    def build():
        mgr = manager_cls(base.coordinates, batch_size=src.batch_size, stride=src.input_stride)
        for s in strides:
            mgr.coordinate_set(s)
        t0 = time.perf_counter()
        if module.transposed:
            mgr.transposed_map(inp.stride, inp.stride // module.stride, module.kernel_size)
        else:
            mgr.kernel_map(inp.stride, inp.stride * module.stride, module.kernel_size)
        sync()
        return time.perf_counter() - t0

    build()
    return float(np.median([build() for _ in range(max(3, repeats // 2))])) * 1e3


def main(args) -> int:
    import torch

    rows = measure(args.method, args.points, args.input, args.device, args.repeats, args.threads)
    report(args, "engine", rows, {"method": args.method, "points": args.points, "input": args.input,
                                  "threads": torch.get_num_threads()})
    return 0
