"""Robot paths through the rows, timed, and the poses along them.

A run is a list of passes: (inter-row x, direction). `plan_path` joins the passes with headland
turns (rounded corners), `drive` times the path with a speed profile (slower in turns, a pause at
the start and the end, small speed changes) and adds the robot's lateral wander in the inter-row;
`Trajectory.pose_at` gives position, heading, pitch and roll at any time, on the terrain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.synth.layout import Terrain


@dataclass(frozen=True)
class Pass:
    """One drive through an inter-row: its x, north-bound or not, and the y span of its rows."""

    x: float
    north: bool
    y0: float
    y1: float


def _fillet(points: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """A polyline with every corner replaced by a circular arc (radius limited by the segments),
    resampled about every `spacing` metres."""
    out = [points[0]]
    for k in range(1, len(points) - 1):
        p0, p1, p2 = points[k - 1], points[k], points[k + 1]
        a = p0 - p1
        b = p2 - p1
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        if la < 1e-9 or lb < 1e-9:
            continue
        a /= la
        b /= lb
        cos_t = float(np.clip(a @ b, -1, 1))
        theta = np.arccos(cos_t)  # interior angle
        if np.pi - theta < 1e-3 or theta < 1e-3:
            out.append(p1)
            continue
        tan_half = np.tan(theta / 2)
        r = min(radius, 0.5 * min(la, lb) * tan_half)
        d = r / tan_half  # distance from the corner to the tangent points
        t1 = p1 + a * d
        t2 = p1 + b * d
        bis = a + b
        bis /= np.linalg.norm(bis)
        centre = p1 + bis * (r / np.sin(theta / 2))
        a1 = np.arctan2(*(t1 - centre)[::-1])
        a2 = np.arctan2(*(t2 - centre)[::-1])
        da = (a2 - a1 + np.pi) % (2 * np.pi) - np.pi
        n = max(int(abs(da) * r / spacing), 2)
        ang = a1 + da * np.linspace(0, 1, n)
        out.extend(np.c_[centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)])
    out.append(points[-1])
    pts = np.array(out)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    keep = np.r_[True, seg > 1e-6]
    pts, s = pts[keep], s[keep]
    grid = np.arange(0.0, s[-1], spacing)
    grid = np.r_[grid, s[-1]]
    return np.c_[np.interp(grid, s, pts[:, 0]), np.interp(grid, s, pts[:, 1])]


def plan_path(passes: list[Pass], headland: float = 3.0, lead_in: float = 5.0,
              radius: float = 1.5, spacing: float = 0.05) -> np.ndarray:
    """(x, y) points every `spacing` m through the passes, joined across the headlands: a U turn
    into the next inter-row, a straight drive along the headland to a farther one, or a loop on
    the headland to come back down the same inter-row."""
    def ends(p: Pass) -> tuple[float, float]:
        south, north = p.y0 - headland, p.y1 + headland
        return (south, north) if p.north else (north, south)

    first = passes[0]
    start, end = ends(first)
    way = [(first.x, start - lead_in if first.north else start + lead_in), (first.x, start),
           (first.x, end)]
    prev = first
    for p in passes[1:]:
        ex, ey = way[-1]
        start, end = ends(p)
        if (ey > (prev.y0 + prev.y1) / 2) != (start > (p.y0 + p.y1) / 2):
            raise ValueError(f"pass at x={p.x} starts at the other end of the block")
        if abs(p.x - ex) < 0.5:
            sgn = 1.0 if prev.north else -1.0
            way += [(ex + 1.6, ey + 1.6 * sgn), (ex, ey + 3.2 * sgn), (ex - 1.6, ey + 1.6 * sgn),
                    (ex, ey)]
        way.append((p.x, start))
        way.append((p.x, end))
        prev = p
    last = passes[-1]
    way.append((last.x, way[-1][1] + (lead_in if last.north else -lead_in) * 0.6))
    pts = np.array(way, dtype=np.float64)
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6]
    return _fillet(pts[keep], radius, spacing)


@dataclass
class Trajectory:
    """A timed path: samples of time, x, y, heading (rad, unwrapped), and the terrain under it."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    terrain: Terrain

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])

    @property
    def length(self) -> float:
        return float(np.sum(np.hypot(np.diff(self.x), np.diff(self.y))))

    def pose_at(self, t) -> dict[str, np.ndarray]:
        """x, y, z (ground), yaw, pitch, roll at times t (clipped to the trajectory)."""
        t = np.clip(np.asarray(t, dtype=np.float64), self.t[0], self.t[-1])
        x = np.interp(t, self.t, self.x)
        y = np.interp(t, self.t, self.y)
        yaw = np.interp(t, self.t, self.yaw)
        z = self.terrain.height(x, y)
        gx, gy = self.terrain.gradient(x, y)
        c, s = np.cos(yaw), np.sin(yaw)
        # slope along and across the heading; a positive pitch lifts the nose (ROS: about -y)
        along = gx * c + gy * s
        across = -gx * s + gy * c
        return {"x": x, "y": y, "z": z, "yaw": yaw, "pitch": -np.arctan(along),
                "roll": np.arctan(across)}


def drive(path: np.ndarray, terrain: Terrain, rng: np.random.Generator, t0: float,
          speed: float = 1.0, wander: float = 0.12, pause: tuple[float, float] = (4.0, 3.0),
          a_lat: float = 0.35, accel: float = 0.4) -> Trajectory:
    """Time a path: cruise `speed` (m/s), slower where it curves, accelerating from and stopping
    to rest, waiting `pause` seconds at the start and end; plus lateral wander (m)."""
    d = np.diff(path, axis=0)
    ds = np.linalg.norm(d, axis=1)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    heading = np.r_[heading, heading[-1]]
    s = np.r_[0.0, np.cumsum(ds)]
    # curvature-limited speed, smoothed over a metre
    dh = np.abs(np.gradient(heading, s, edge_order=1))
    k = max(int(1.0 / max(np.median(ds), 1e-3)), 1)
    curv = np.convolve(dh, np.ones(k) / k, mode="same")
    v_cruise = speed * (1 + 0.05 * np.sin(2 * np.pi * s / rng.uniform(30, 60) + rng.uniform(0, 6.3)))
    v = np.minimum(v_cruise, np.sqrt(a_lat / np.maximum(curv, 1e-6)))
    v = np.maximum(v, 0.15)
    # acceleration limits, forward and backward passes (v^2 = v0^2 + 2 a ds)
    v[0] = 0.05
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * accel * ds[i - 1]))
    v[-1] = 0.05
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * accel * ds[i]))
    dt = ds / np.maximum(0.5 * (v[1:] + v[:-1]), 0.05)
    t = t0 + pause[0] + np.r_[0.0, np.cumsum(dt)]
    # lateral wander: a smooth random offset normal to the path, and a little heading wobble
    off = np.zeros_like(s)
    for wl in (9.0, 23.0, 47.0):
        off += wander / 2 * np.sin(2 * np.pi * s / (wl * rng.uniform(0.8, 1.2)) + rng.uniform(0, 6.3))
    x = path[:, 0] - np.sin(heading) * off
    y = path[:, 1] + np.cos(heading) * off
    yaw = heading + 0.01 * np.sin(2 * np.pi * s / rng.uniform(3, 6) + rng.uniform(0, 6.3))
    # the pauses: the robot stands still at both ends
    t = np.r_[t0, t, t[-1] + pause[1]]
    x = np.r_[x[0], x, x[-1]]
    y = np.r_[y[0], y, y[-1]]
    yaw = np.r_[yaw[0], yaw, yaw[-1]]
    return Trajectory(t, x, y, yaw, terrain)
