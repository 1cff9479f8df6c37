"""LiDAR models: ray patterns, mounting on the robot, range noise, detection limits, intensities.

- Velodyne VLP-16: 16 lasers at -15..+15 degrees in 2 degree steps (fired in the interleaved order
  of the real unit), 1,800 firings per turn (0.2 degrees at 10 Hz), 2.304 us between lasers,
  +-3 cm range noise, up to 100 m; an unorganised cloud of the returns (ring = laser by elevation).
- Livox MID360: a non-repetitive pattern over 360 x -7..52 degrees: each frame continues a
  low-discrepancy sequence, so coverage grows with integration time; 20,000 points a frame
  (200,000 points/s at 10 Hz), 4 laser lines, 40 m at 10 % reflectivity and 70 m at 80 %, 0.1 m
  minimum range; points without a return stay in the message as zeros (as the driver sends them).
- Ouster OS1-16: 16 beams over +-16.6 degrees with the unit's per-beam azimuth offsets, 1,024
  columns, an organised 16 x 1024 cloud with zeros where nothing returned, +-3 cm noise, 120 m.

A `Mount` places a sensor on a robot (x forward, y left, z up from the ground). `scan` casts one
frame from a trajectory: each ray leaves from where the sensor is at its firing time, and the points
are expressed in the sensor frame at the frame's start time, so motion skews the cloud as it does
for the real drivers (no de-skewing).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vinebench.synth.geometry import Scene
from vinebench.synth.trajectory import Trajectory

PLASTIC = 1.324717957244746  # the plastic number: the R2 low-discrepancy sequence's base
R2 = (1 / PLASTIC, 1 / PLASTIC**2)


@dataclass(frozen=True)
class Mount:
    """Sensor position (m) and orientation (rad, roll-pitch-yaw) in the robot base frame."""

    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def rotation(self) -> np.ndarray:
        return rpy_matrix(*self.rpy)


def rpy_matrix(roll, pitch, yaw) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), as in ROS."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass
class Pattern:
    """The rays of one frame in the sensor frame."""

    directions: np.ndarray  # (N, 3) unit
    dt: np.ndarray          # (N,) seconds after the frame start
    channel: np.ndarray     # (N,) ring / line / beam


@dataclass
class Frame:
    """One simulated frame: every ray, hit or not, in the order the sensor reports them."""

    xyz: np.ndarray          # (N, 3) float32, sensor frame at the frame start (0 where no return)
    valid: np.ndarray        # (N,) bool
    range: np.ndarray        # (N,) metres (0 where no return)
    reflectivity: np.ndarray # (N,) 0..1 of the surface hit
    cos_incidence: np.ndarray
    retro: np.ndarray
    dt: np.ndarray
    channel: np.ndarray
    stamp: float             # frame start time (s)


@dataclass(frozen=True)
class Lidar:
    """What every model shares; subclasses give the pattern, limits and intensity scale."""

    name: str
    frame_id: str
    period: float = 0.1
    range_sigma: float = 0.015
    min_range: float = 0.5
    dropout: float = 0.01

    def pattern(self, frame_index: int, rng: np.random.Generator) -> Pattern:
        raise NotImplementedError

    def max_range(self, reflectivity: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @property
    def nominal_points(self) -> int:
        raise NotImplementedError


# firing order of the VLP-16's lasers and their elevations (degrees)
VLP16_ELEVATIONS = np.array([-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15], float)


def _fixed_pattern(az: np.ndarray, el: np.ndarray, dt: np.ndarray, ring: np.ndarray) -> Pattern:
    """A read-only Pattern of unit ray directions from azimuths and elevations (radians)."""
    d = np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    for a in (d, dt, ring):
        a.flags.writeable = False
    return Pattern(d, dt, ring)


@lru_cache(maxsize=4)
def _vlp16_base(n: int, period: float) -> Pattern:
    """The VLP-16 pattern of a frame starting at azimuth 0 (read-only, shared)."""
    firing = np.repeat(np.arange(n), 16)
    laser = np.tile(np.arange(16), n)
    dt = firing * (period / n) + laser * 2.304e-6
    az = -(2 * np.pi * dt / period)  # clockwise seen from above
    el = np.deg2rad(VLP16_ELEVATIONS[laser])
    ring = np.argsort(np.argsort(VLP16_ELEVATIONS))[laser].astype(np.uint16)
    return _fixed_pattern(az, el, dt, ring)


@dataclass(frozen=True)
class VLP16(Lidar):
    name: str = "velodyne"
    frame_id: str = "velodyne"
    azimuth_step_deg: float = 0.2
    range_sigma: float = 0.015
    min_range: float = 0.9
    max_m: float = 100.0

    @property
    def firings(self) -> int:
        return int(round(360.0 / self.azimuth_step_deg))

    @property
    def nominal_points(self) -> int:
        return 16 * self.firings

    def pattern(self, frame_index: int, rng: np.random.Generator) -> Pattern:
        base = _vlp16_base(self.firings, self.period)
        # the turn is not locked to the frame clock: each frame starts at a slightly different angle
        phase = rng.uniform(0, np.deg2rad(self.azimuth_step_deg))
        c, s = np.cos(phase), np.sin(phase)
        d = base.directions.copy()
        d[:, 0] = c * base.directions[:, 0] + s * base.directions[:, 1]
        d[:, 1] = -s * base.directions[:, 0] + c * base.directions[:, 1]
        return Pattern(d, base.dt, base.channel)

    def max_range(self, reflectivity):
        return np.minimum(self.max_m, 35.0 + 80.0 * np.sqrt(reflectivity))


@dataclass(frozen=True)
class MID360(Lidar):
    name: str = "livox"
    frame_id: str = "livox_frame"
    points: int = 20_000
    range_sigma: float = 0.02
    min_range: float = 0.1
    elevation_deg: tuple[float, float] = (-7.0, 52.0)

    @property
    def nominal_points(self) -> int:
        return self.points

    def pattern(self, frame_index: int, rng: np.random.Generator) -> Pattern:
        n = self.points
        seq = np.arange(n, dtype=np.float64) + float(frame_index) * n
        u = (0.5 + seq * R2[0]) % 1.0
        v = (0.5 + seq * R2[1]) % 1.0
        lo, hi = np.sin(np.deg2rad(self.elevation_deg))
        el = np.arcsin(lo + v * (hi - lo))
        az = 2 * np.pi * u
        line = (seq % 4).astype(np.uint8)
        # the four lines sweep the circle once per frame, each a quarter turn apart
        sweep = (u + line / 4.0) % 1.0
        order = np.argsort(sweep, kind="stable")
        az, el, line, sweep = az[order], el[order], line[order], sweep[order]
        d = np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
        return Pattern(d, sweep * self.period, line)

    def max_range(self, reflectivity):
        return np.minimum(70.0, 40.0 * (np.maximum(reflectivity, 1e-3) / 0.1) ** 0.27)


# OS1-16 (gen 1) beam altitude and azimuth offset angles (degrees)
OS1_16_ALTITUDES = np.linspace(16.6, -16.6, 16)
OS1_16_AZIMUTHS = np.tile([3.06, 0.88, -1.30, -3.48], 4)


@lru_cache(maxsize=4)
def _os1_base(w: int, period: float) -> Pattern:
    """The OS1-16 pattern (fixed encoder columns; read-only, shared)."""
    beam = np.repeat(np.arange(16), w)   # row-major: ring 0 (top) first
    col = np.tile(np.arange(w), 16)
    enc = 2 * np.pi * col / w
    az = np.pi - enc - np.deg2rad(OS1_16_AZIMUTHS[beam])
    el = np.deg2rad(OS1_16_ALTITUDES[beam])
    return _fixed_pattern(az, el, col * (period / w), beam.astype(np.uint16))


@dataclass(frozen=True)
class OS1_16(Lidar):
    name: str = "ouster"
    frame_id: str = "os_sensor"
    columns: int = 1024
    range_sigma: float = 0.03
    min_range: float = 0.8
    max_m: float = 120.0

    @property
    def nominal_points(self) -> int:
        return 16 * self.columns

    def pattern(self, frame_index: int, rng: np.random.Generator) -> Pattern:
        return _os1_base(self.columns, self.period)

    def max_range(self, reflectivity):
        return np.minimum(self.max_m, 45.0 + 90.0 * np.sqrt(reflectivity))


def sensor_model(name: str, resolution: str = "full") -> Lidar:
    """The model of a sensor at full resolution, or at "low" resolution (real lighter modes:
    VLP-16 at 0.4 degrees, a Livox frame of 5,000 points, the OS1's 512 columns) for tiny twins."""
    low = resolution == "low"
    if name == "velodyne":
        return VLP16(azimuth_step_deg=0.4 if low else 0.2)
    if name == "livox":
        return MID360(points=5_000 if low else 20_000)
    if name == "ouster":
        return OS1_16(columns=512 if low else 1024)
    raise ValueError(f"unknown sensor {name!r}")


def scan(scene: Scene, traj: Trajectory, mount: Mount, lidar: Lidar, t_start: float,
         frame_index: int, rng: np.random.Generator) -> Frame:
    """Simulate one frame starting at `t_start`."""
    pat = lidar.pattern(frame_index, rng)
    n = len(pat.dt)
    p0 = traj.pose_at(t_start)
    p1 = traj.pose_at(t_start + lidar.period)
    f = pat.dt / lidar.period
    # per-ray robot pose: position and heading blended over the frame, tilt of the frame start
    x = p0["x"] + f * (p1["x"] - p0["x"])
    y = p0["y"] + f * (p1["y"] - p0["y"])
    z = p0["z"] + f * (p1["z"] - p0["z"])
    yaw = p0["yaw"] + f * (p1["yaw"] - p0["yaw"])
    tilt = rpy_matrix(float(p0["roll"]), float(p0["pitch"]), 0.0)
    rm = mount.rotation()
    d_base = pat.directions @ (tilt @ rm).T
    m_base = tilt @ np.asarray(mount.xyz)
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.empty((n, 3))
    d[:, 0] = c * d_base[:, 0] - s * d_base[:, 1]
    d[:, 1] = s * d_base[:, 0] + c * d_base[:, 1]
    d[:, 2] = d_base[:, 2]
    o = np.empty((n, 3))
    o[:, 0] = x + c * m_base[0] - s * m_base[1]
    o[:, 1] = y + s * m_base[0] + c * m_base[1]
    o[:, 2] = z + m_base[2]
    hits = scene.cast(o, d)
    t = hits.t
    hit = np.isfinite(t)
    r = np.where(hit, t + rng.normal(0.0, lidar.range_sigma, n), 0.0)
    valid = hit & (t <= lidar.max_range(hits.reflectivity)) & (r >= lidar.min_range)
    valid &= rng.uniform(0, 1, n) >= lidar.dropout
    r = np.where(valid, r, 0.0)
    world = o + d * r[:, None]
    # into the sensor frame at the frame start
    y0 = float(p0["yaw"])
    r0 = rpy_matrix(0.0, 0.0, y0) @ tilt @ rm
    o0 = np.array([float(p0["x"]), float(p0["y"]), float(p0["z"])]) + \
        rpy_matrix(0.0, 0.0, y0) @ m_base
    local = (world - o0) @ r0
    local[~valid] = 0.0
    return Frame(local.astype(np.float32), valid, r, hits.reflectivity, hits.cos_incidence,
                 hits.retro, pat.dt, pat.channel, t_start)


def sensor_pose(traj: Trajectory, mount: Mount, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), rotation (3, 3)) of a mounted sensor in the local world frame at time t."""
    p = traj.pose_at(t)
    rot = rpy_matrix(float(p["roll"]), float(p["pitch"]), float(p["yaw"]))
    pos = np.array([float(p["x"]), float(p["y"]), float(p["z"])]) + rot @ np.asarray(mount.xyz)
    return pos, rot @ mount.rotation()
