"""A small procedurally generated scan set, laid out on the real sites' coordinates.

Each site is a block of vine rows running north-south across its test zones, with posts, canopy
along the wires, gently rolling ground and a few boundary landmarks. Structures are fixed per site;
the canopy changes with the month. Scans are sampled along corridors between rows, in the sensor
frame, with per-scan noise. Every zone protocol runs on it unchanged; it is marked synthetic.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vinebench.data.store import DatasetStore, RunData, write_store
from vinebench.errors import DataError
from vinebench.paths import cache_dir

DEMO_VERSION = 1


@dataclass(frozen=True)
class Site:
    dataset: str
    site: str
    utm_zone: int
    centres: tuple[tuple[float, float], ...]
    row_spacing: float
    sensors: dict[str, tuple[int, float]]  # name -> (points per scan, mount height)
    campaigns: tuple[str, ...]
    step: float


def _site(dataset: str) -> Site:
    from vinebench.protocols.catalogue import BLT_ZONE_CENTRES, TEMPO_ZONE_CENTRES

    if dataset == "tempo-vine":
        return Site("tempo-vine", "aglie", 32, TEMPO_ZONE_CENTRES, 2.0,
                    {"livox": (4000, 0.45), "velodyne": (5000, 0.75)},
                    ("2024-02-15", "2024-06-12"), 3.0)
    if dataset == "blt":
        return Site("blt", "ktima", 34, BLT_ZONE_CENTRES, 2.5, {"ouster": (4000, 1.0)},
                    ("2022-03-24", "2022-06-15"), 2.0)
    raise DataError(f"no default data for dataset {dataset!r}: pass --data with a store")


class _World:
    """The fixed structure of one site, and its look in one month."""

    def __init__(self, site: Site):
        rng = np.random.default_rng(7)
        xy = np.array(site.centres)
        lo, hi = xy.min(axis=0) - 25.0, xy.max(axis=0) + 25.0
        self.lo, self.hi = lo, hi
        self.rows_x = np.arange(lo[0], hi[0], site.row_spacing)
        self.posts = [np.sort(rng.uniform(lo[1], hi[1], int((hi[1] - lo[1]) / 6))) for _ in self.rows_x]
        self.row_phase = rng.uniform(0, 2 * np.pi, (len(self.rows_x), 3))
        n_marks = 12
        side = rng.integers(0, 4, n_marks)
        t = rng.uniform(0, 1, n_marks)
        mx = np.where(side < 2, lo[0] - 6 + (hi[0] - lo[0] + 12) * t, np.where(side == 2, lo[0] - 6, hi[0] + 6))
        my = np.where(side >= 2, lo[1] - 6 + (hi[1] - lo[1] + 12) * t, np.where(side == 0, lo[1] - 6, hi[1] + 6))
        self.marks = np.c_[mx, my, rng.uniform(1.5, 6.0, n_marks), rng.uniform(2.0, 9.0, n_marks)]
        self.corridors = [self.rows_x[np.argmin(np.abs(self.rows_x - c))] + site.row_spacing / 2
                          for c in sorted({float(c[0]) for c in site.centres})]

    def ground_z(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 0.4 * np.sin((x - self.lo[0]) / 23.0) + 0.3 * np.cos((y - self.lo[1]) / 31.0)

    def sample(self, pos: np.ndarray, month: int, n: int, rng: np.random.Generator,
               radius: float = 40.0) -> np.ndarray:
        """n world points (x, y, z, intensity) seen from `pos`, in world coordinates."""
        canopy = {1: 0.1, 2: 0.1, 3: 0.2, 4: 0.4, 5: 0.7, 6: 1.0, 7: 1.0, 8: 0.9, 9: 0.6}.get(month, 0.3)
        parts = []
        near = np.flatnonzero(np.abs(self.rows_x - pos[0]) < radius)
        # canopy and wires along the rows
        k = int(n * 0.55)
        r = rng.choice(near, k)
        y = pos[1] + rng.uniform(-radius, radius, k)
        thick = 0.15 + 0.35 * canopy * (1 + 0.5 * np.sin(y / 7.0 + self.row_phase[r, 0])
                                         * np.cos(y / 13.0 + self.row_phase[r, 1]))
        x = self.rows_x[r] + rng.normal(0, 1, k) * thick
        z = 0.8 + rng.uniform(0, 1, k) * (0.6 + 1.0 * canopy * (1 + 0.3 * np.sin(y / 5 + self.row_phase[r, 2])))
        parts.append(np.c_[x, y, z + self.ground_z(x, y), np.full(k, 40.0)])
        # posts
        px = np.concatenate([np.full(len(self.posts[i]), self.rows_x[i]) for i in near])
        py = np.concatenate([self.posts[i] for i in near])
        k = int(n * 0.1)
        j = rng.integers(0, len(px), k)
        z = rng.uniform(0, 2.0, k)
        parts.append(np.c_[px[j] + rng.normal(0, 0.04, k), py[j] + rng.normal(0, 0.04, k),
                           z + self.ground_z(px[j], py[j]), np.full(k, 80.0)])
        # landmarks: boxes of half-size s and height h
        k = int(n * 0.1)
        j = rng.integers(0, len(self.marks), k)
        m = self.marks[j]
        x = m[:, 0] + rng.uniform(-1, 1, k) * m[:, 2]
        y = m[:, 1] + rng.uniform(-1, 1, k) * m[:, 2]
        z = rng.uniform(0, 1, k) * m[:, 3]
        parts.append(np.c_[x, y, z + self.ground_z(x, y), np.full(k, 120.0)])
        # ground
        k = n - sum(len(p) for p in parts)
        rr = radius * np.sqrt(rng.uniform(0, 1, k))
        a = rng.uniform(0, 2 * np.pi, k)
        x, y = pos[0] + rr * np.cos(a), pos[1] + rr * np.sin(a)
        parts.append(np.c_[x, y, self.ground_z(x, y) + rng.normal(0, 0.03, k), np.full(k, 10.0)])
        pts = np.concatenate(parts)
        keep = np.hypot(pts[:, 0] - pos[0], pts[:, 1] - pos[1]) < radius
        return pts[keep]


def _path(world: _World, reverse_half: bool, step: float) -> np.ndarray:
    """(x, y, heading) poses along the corridors, serpentine, sampled every `step` metres."""
    poses = []
    corridors = list(world.corridors)
    half = len(corridors) // 2
    for i, x in enumerate(corridors):
        north = i % 2 == 0
        if reverse_half and i >= half:
            north = not north
        ys = np.arange(world.lo[1] + 5, world.hi[1] - 5, step)
        ys = ys if north else ys[::-1]
        heading = np.pi / 2 if north else -np.pi / 2
        poses += [(x, y, heading) for y in ys]
    return np.array(poses)


def generate(dataset: str, out: Path, seed: int = 0) -> DatasetStore:
    """Write the demo scan set of `dataset` as a store at `out`."""
    site = _site(dataset)
    world = _World(site)
    runs = []
    for campaign in site.campaigns:
        month = int(campaign[5:7])
        for run_name, reverse in (("run1", False), ("run2", True)):
            poses = _path(world, reverse, site.step)
            for sensor, (n_points, height) in site.sensors.items():
                rng = np.random.default_rng([seed, month, int(reverse), len(sensor)])
                clouds, rows = [], []
                for i, (x, y, heading) in enumerate(poses):
                    jitter = rng.normal(0, 0.3, 2)
                    pos = np.array([x + 0.1 * jitter[0], y + jitter[1]])
                    pts = world.sample(pos, month, n_points, rng)
                    c, s = np.cos(-heading), np.sin(-heading)
                    dx, dy = pts[:, 0] - pos[0], pts[:, 1] - pos[1]
                    dz = pts[:, 2] - world.ground_z(pos[:1], pos[1:])[0] - height
                    local = np.c_[c * dx - s * dy, s * dx + c * dy, dz, pts[:, 3]]
                    local[:, :3] += rng.normal(0, 0.02, (len(local), 3))
                    clouds.append(local.astype(np.float32))
                    rows.append({
                        "scan_id": f"{campaign}_{run_name}_{sensor}_{i:05d}", "site": site.site,
                        "section": "trellis", "campaign": campaign, "date": campaign,
                        "month": month, "run": run_name, "sensor": sensor, "timestamp": float(i),
                        "easting": float(pos[0]), "northing": float(pos[1]),
                        "utm_zone": site.utm_zone, "fix_status": 2,
                    })
                runs.append(RunData(pd.DataFrame(rows), clouds))
    return write_store(out, dataset, runs, synthetic=True,
                       source={"kind": "demo", "version": DEMO_VERSION, "seed": seed})


def default_store(dataset: str, seed: int = 0) -> DatasetStore:
    """The demo store of `dataset`, built once into the cache folder and reused."""
    target = cache_dir() / "demo" / f"{dataset}-v{DEMO_VERSION}-seed{seed}"
    if not (target / "store.json").is_file():
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
        try:
            generate(dataset, tmp, seed)
            try:
                tmp.rename(target)
            except OSError:
                if not (target / "store.json").is_file():  # not a concurrent builder's result
                    raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return DatasetStore.open(target)
