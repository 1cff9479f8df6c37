"""`vinebench bench synth`: synthetic scans per second for each sensor model.

Each sensor scans its twin's world in the campaign of densest vegetation (TEMPO-VINE's last June
for the VLP-16 and the MID360, BLT's mid-July for the OS1-16), driving run1; a scan is the ray
pattern, the Embree ray cast, noise and detection, and the encoding into its ROS message (the
bag write itself is left out). The scene build is timed apart.
"""

from __future__ import annotations

import os
import time

import numpy as np

from vinebench.bench.common import add_output_options, report
from vinebench.arguments import seed_int

SCENES = {"velodyne": ("tempo-vine", 5), "livox": ("tempo-vine", 5), "ouster": ("blt", 8)}


def register(sub) -> None:
    p = sub.add_parser("synth", help="synthetic twin: scans per second of each simulated sensor")
    p.add_argument("--sensor", default="velodyne,livox,ouster",
                   help="sensors, comma-separated (default: %(default)s)")
    p.add_argument("--scans", type=int, default=60, help="scans per timed pass (default %(default)s)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=0,
                   help="Embree threads (default 0: all cores)")
    p.add_argument("--resolution", choices=("full", "low"), default="full")
    p.add_argument("--seed", type=seed_int, default=0)
    add_output_options(p, "synth")
    p.set_defaults(func=main)


def main(args) -> int:
    from vinebench.data import livox
    from vinebench.synth import recorder as rec
    from vinebench.synth.campaigns import MOUNTS, campaigns
    from vinebench.synth.sensors import scan, sensor_model

    rows = []
    scenes: dict[tuple[str, int], tuple] = {}
    for name in [s.strip() for s in args.sensor.split(",") if s.strip()]:
        dataset, index = SCENES[name]
        key = (dataset, index)
        t0 = time.perf_counter()
        if key not in scenes:
            w, scene = rec.campaign_scene(dataset, index, args.seed, args.threads)
            run = campaigns(dataset, args.seed)[index].runs[0]
            traj = rec.trajectory_of(w, run, args.seed)
            # the acceleration structure is built on the first cast: count it in the build time
            lidar = sensor_model(name, args.resolution)
            scan(scene, traj, MOUNTS[name], lidar, traj.start, 0, np.random.default_rng(0))
            scenes[key] = (w, scene, traj, time.perf_counter() - t0)
        w, scene, traj, build_s = scenes[key]
        lidar = sensor_model(name, args.resolution)
        ts = np.linspace(traj.start + 10, traj.end - 10, args.scans)
        points, sizes = [], []

        def one(k: int, t: float, encode: bool):
            rng = np.random.default_rng([args.seed, k])
            f = scan(scene, traj, MOUNTS[name], lidar, float(t), k, rng)
            if encode:
                if name == "velodyne":
                    raw = rec.velodyne_points(f, rng).tobytes()
                elif name == "livox":
                    raw = livox.encode_cdr(int(t * 1e9), rec.livox_points(f, rng))
                else:
                    raw = rec.ouster_points(f, lidar.columns, rng).tobytes()
                sizes.append(len(raw))
            return f

        for k, t in enumerate(ts[:3]):  # warm-up
            points.append(int(one(k, t, True).valid.sum()))
        sim, full = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            for k, t in enumerate(ts):
                one(k, t, False)
            sim.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for k, t in enumerate(ts):
                f = one(k, t, True)
                points.append(int(f.valid.sum()))
            full.append(time.perf_counter() - t0)
        rows.append({
            "sensor": name, "dataset": dataset, "resolution": args.resolution,
            "rays_per_scan": lidar.nominal_points, "returns_per_scan": int(np.mean(points)),
            "scans": args.scans, "scans_per_s": args.scans / float(np.median(full)),
            "cast_only_scans_per_s": args.scans / float(np.median(sim)),
            "ms_per_scan": 1000 * float(np.median(full)) / args.scans,
            "message_kb": float(np.mean(sizes)) / 1024,
            "triangles": scene.triangles, "scene_build_s": build_s,
            "threads": args.threads or os.cpu_count(),
        })
    report(args, "synth", rows, {"note": "one process; the generator runs one such process per "
                                         "CPU core over the campaigns"})
    return 0
