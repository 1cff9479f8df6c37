"""Recording a campaign: drive each run through the campaign's scene and write one bag per run.

TEMPO-VINE runs go to ROS 2 MCAP bags with /velodyne/velodyne_points (PointCloud2 XYZIRT),
/livox/lidar (livox_ros_driver2/CustomMsg) and /piksi/navsatfix; BLT runs to ROS 1 bags (LZ4
chunks) with /os_cloud_node/points (organised OS1 PointCloud2) and /gps/fix. Messages are written in
receive-time order; a lidar message is received a little after its last point, a fix a little
after its epoch. Every random draw comes from a stream keyed by (seed, site, campaign, run, sensor,
frame), so a bag does not depend on how the campaigns were spread over worker processes.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vinebench.data import livox
from vinebench.data.bagwriter import OUSTER_DTYPE, TOPICS, VELODYNE_DTYPE, BagWriter
from vinebench.data.gnss import latlon_to_utm
from vinebench.data.navsatfix import NAVSATFIX
from vinebench.data.sampling import distance_sample
from vinebench.synth import gnss
from vinebench.sites import SENSORS
from vinebench.synth.campaigns import ANTENNA, MOTION, MOUNTS, SPEED, RunSpec, campaigns
from vinebench.synth.geometry import Scene
from vinebench.synth.phenology import phenology
from vinebench.synth.presets import Preset
from vinebench.synth.sensors import Frame, Lidar, scan, sensor_model, sensor_pose
from vinebench.synth.trajectory import Trajectory, drive, plan_path
from vinebench.synth.layout import World, world
from vinebench.synth.scene import scene_meshes

SENSOR_IDS = {"velodyne": 1, "livox": 2, "ouster": 3}
LATENCY = {"velodyne": 0.012, "livox": 0.004, "ouster": 0.008, "gnss": 0.035}
CONTAINER = {"tempo-vine": "mcap", "blt": "ros1-lz4"}
GNSS_TOPIC = {"tempo-vine": TOPICS["gnss-tempo-vine"], "blt": TOPICS["gnss-blt"]}
LIVOX_OFFSET = 0.037  # the two lidars of the Husky are not synchronised


@dataclass
class RunWritten:
    """What was written for one run."""

    bag: str
    dataset: str
    campaign: str
    section: str
    run: str
    frames: dict[str, int] = field(default_factory=dict)
    fixes: int = 0
    status_counts: dict[int, int] = field(default_factory=dict)
    length_m: float = 0.0
    seconds: float = 0.0


def campaign_scene(dataset: str, index: int, seed: int, nthreads: int = 0) -> tuple[World, Scene]:
    w = world(dataset, seed)
    spec = campaigns(dataset, seed)[index]
    ph = phenology(w.site, spec.date)
    return w, Scene(scene_meshes(w, ph, index), seed=seed * 1000 + index, nthreads=nthreads)


def trajectory_of(w: World, run: RunSpec, seed: int) -> Trajectory:
    rng = np.random.default_rng([seed, w.utm_zone, 20, run.campaign_index, run.seed_key])
    path = plan_path(list(run.passes))
    speed = SPEED[run.dataset] * rng.uniform(0.93, 1.0)
    return drive(path, w.terrain, rng, t0=run.start, speed=speed, passes=list(run.passes),
                 motion=MOTION[run.dataset])


def antenna_track(w: World, traj: Trajectory, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """True UTM easting, northing and ellipsoidal height of the GNSS antenna at times t."""
    mount = ANTENNA[w.dataset]
    p = traj.pose_at(t)
    c, s = np.cos(p["yaw"]), np.sin(p["yaw"])
    mx, my, mz = mount.xyz
    x = p["x"] + c * mx - s * my
    y = p["y"] + s * mx + c * my
    e, n = w.to_utm(x, y)
    return e, n, w.altitude + p["z"] + mz


def simulate_fixes(w: World, traj: Trajectory, run: RunSpec, seed: int) -> gnss.Fixes:
    rng = np.random.default_rng([seed, w.utm_zone, 21, run.campaign_index, run.seed_key])
    rate = gnss.GnssModel().rate_hz
    t = np.arange(np.ceil(run.start * rate) / rate, traj.end + 0.5, 1.0 / rate)
    e, n, alt = antenna_track(w, traj, t)
    return gnss.simulate(t, e, n, alt, w.utm_zone, rng)


def frame_times(fixes: gnss.Fixes, traj: Trajectory, lidar: Lidar, p: Preset, dataset: str,
                offset: float, rng: np.random.Generator) -> np.ndarray:
    """Start times of the frames written for one sensor."""
    if p.frames == "continuous":
        return np.arange(traj.start + offset, traj.end - lidar.period, lidar.period)
    # The frames nearest the fixes the ingest's distance sampling will keep (same rule, same code),
    # thinned away from the test zones where the preset says so.
    usable = (fixes.status >= 0) & ((fixes.lat != 0) | (fixes.lon != 0))
    e, n = latlon_to_utm(fixes.lat[usable], fixes.lon[usable], {"tempo-vine": 32, "blt": 34}[dataset])
    keep = distance_sample(e, n, p.step[lidar.name])
    sparse = p.sparse_step.get(lidar.name)
    if sparse is not None:
        thinned = keep[distance_sample(e[keep], n[keep], sparse)]
        near = near_test_zones(dataset, e[keep], n[keep], p.dense_margin)
        keep = np.union1d(keep[near], thinned)
    t = fixes.t[usable][keep]
    t = t + offset + rng.uniform(-0.04, 0.04, len(t)) - lidar.period / 2
    return t[(t >= traj.start) & (t <= traj.end - lidar.period)]


def near_test_zones(dataset: str, easting: np.ndarray, northing: np.ndarray,
                    margin: float) -> np.ndarray:
    """Whether each position lies within `margin` metres of a test zone of the dataset's
    zone-based protocols."""
    from vinebench.protocols.catalogue import PROTOCOLS
    from vinebench.protocols.zones import ZoneProtocol

    zones = next(p for p in PROTOCOLS if isinstance(p, ZoneProtocol) and p.dataset == dataset)
    return replace(zones, half_width=zones.half_width + margin).in_zone(easting, northing)


# ------------------------------------------------------------------------------------- encoding

def velodyne_points(f: Frame, rng) -> np.ndarray:
    v = f.valid
    pts = np.zeros(int(v.sum()), dtype=VELODYNE_DTYPE)
    for j, c in enumerate("xyz"):
        pts[c] = f.xyz[v, j]
    inten = 100 * f.reflectivity[v] * (0.55 + 0.45 * f.cos_incidence[v]) * rng.uniform(0.93, 1.07, len(pts))
    inten = np.where(f.retro[v], rng.uniform(200, 255, len(pts)), np.clip(inten, 0, 100))
    pts["intensity"] = np.round(inten)
    pts["ring"] = f.channel[v]
    pts["time"] = f.dt[v]
    return pts


def livox_points(f: Frame, rng) -> np.ndarray:
    refl = 150 * f.reflectivity * (0.6 + 0.4 * f.cos_incidence) * rng.uniform(0.92, 1.08, len(f.dt))
    refl = np.where(f.retro, rng.uniform(200, 255, len(f.dt)), np.clip(refl, 0, 150))
    refl = np.where(f.valid, np.round(refl), 0).astype(np.uint8)
    return livox.points_array(f.xyz[:, 0], f.xyz[:, 1], f.xyz[:, 2], reflectivity=refl,
                              offset_time=np.round(f.dt * 1e9).astype(np.uint32),
                              tag=np.where(f.valid, 0x10, 0).astype(np.uint8), line=f.channel)


def ouster_points(f: Frame, columns: int, rng) -> np.ndarray:
    n = len(f.dt)
    v = f.valid
    pts = np.zeros(n, dtype=OUSTER_DTYPE)
    for j, c in enumerate("xyz"):
        pts[c] = f.xyz[:, j]
    r = np.maximum(f.range, 0.5)
    signal = f.reflectivity * (0.5 + 0.5 * f.cos_incidence) * 6000 / (1 + (r / 15) ** 2)
    signal = np.where(f.retro, 20000.0, signal) * rng.uniform(0.9, 1.1, n)
    pts["intensity"] = np.where(v, np.round(signal), 0)
    pts["t"] = np.round(f.dt * 1e9).astype(np.uint32)
    pts["reflectivity"] = np.where(v, np.clip(f.reflectivity * 255 * 100, 0, 65535), 0).astype(np.uint16)
    pts["ring"] = f.channel
    pts["ambient"] = rng.integers(20, 600, n).astype(np.uint16)
    pts["range"] = np.where(v, np.round(f.range * 1000), 0).astype(np.uint32)
    return pts.reshape(16, columns)


def encode_navsatfix(stamp_ns: int, status: int, lat: float, lon: float, alt: float,
                     cov: tuple[float, float, float], ros1: bool, frame_id: str = "gps",
                     seq: int = 0, service: int = 3) -> bytes:
    """sensor_msgs/NavSatFix serialized without message objects (byte for byte what rosbags
    writes: plain little-endian CDR for ROS 2, the ROS 1 wire format for ROS 1); covariance
    diagonal (east, north, up variances), covariance type 2 (diagonal known)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    fid = frame_id.encode()
    c = (cov[0], 0.0, 0.0, 0.0, cov[1], 0.0, 0.0, 0.0, cov[2])
    if ros1:
        return (struct.pack("<IIII", seq, sec, nsec, len(fid)) + fid
                + struct.pack("<bH3d9dB", status, service, lat, lon, alt, *c, 2))
    head = struct.pack("<4siII", b"\x00\x01\x00\x00", sec, nsec, len(fid) + 1) + fid + b"\x00"
    pos = len(head) - 4                     # CDR alignment counts from after the 4-byte header
    head += b"\x00" * ((-pos) % 2)
    head += struct.pack("<bxH", status, service)
    pos = len(head) - 4
    head += b"\x00" * ((-pos) % 8)
    return head + struct.pack("<3d9dB", lat, lon, alt, *c, 2)


def write_run(w: World, scene: Scene, run: RunSpec, p: Preset, seed: int, root: Path,
              sensors: tuple[str, ...] | None = None) -> RunWritten:
    """Write the run's bag: its fixes and the frames of `sensors` (all the dataset's by default).
    Each sensor's frames come from its own random streams, so they are the same whichever other
    sensors are written with them."""
    t_start = time.perf_counter()
    traj = trajectory_of(w, run, seed)
    fixes = simulate_fixes(w, traj, run, seed)
    sensors = SENSORS[run.dataset] if sensors is None else sensors
    base = [seed, w.utm_zone, 30, run.campaign_index, run.seed_key]
    events: list[tuple[float, int, str, int, float]] = []  # (receive time, order, kind, k, stamp)
    models: dict[str, Lidar] = {}
    for s in sensors:
        lidar = models[s] = sensor_model(s, p.resolution_of(s))
        offset = LIVOX_OFFSET if s == "livox" else 0.0
        times = frame_times(fixes, traj, lidar, p, run.dataset, offset,
                            np.random.default_rng(base + [SENSOR_IDS[s], 0]))
        events += [(t + lidar.period + LATENCY[s], SENSOR_IDS[s], s, k, t) for k, t in enumerate(times)]
    events += [(t + LATENCY["gnss"], 0, "gnss", i, t) for i, t in enumerate(fixes.t)]
    events.sort()
    out = RunWritten(run.bag_path, run.dataset, run.date, run.section, run.run)
    path = root / run.bag_path
    path.parent.mkdir(parents=True, exist_ok=True)
    with BagWriter(path, CONTAINER[run.dataset]) as writer:
        for log_t, _, kind, k, stamp in events:
            log_ns = int(round(log_t * 1e9))
            stamp_ns = int(round(stamp * 1e9))
            if kind == "gnss":
                h2, v2 = float(fixes.sigma_h[k]) ** 2, float(fixes.sigma_v[k]) ** 2
                raw = encode_navsatfix(stamp_ns, int(fixes.status[k]), float(fixes.lat[k]),
                                       float(fixes.lon[k]), float(fixes.alt[k]), (h2, h2, v2),
                                       writer.ros1, seq=k + 1)
                writer.write_raw(GNSS_TOPIC[run.dataset], NAVSATFIX, log_ns, raw)
                continue
            lidar = models[kind]
            rng = np.random.default_rng(base + [SENSOR_IDS[kind], 1, k])
            index = int(round((stamp - run.start) / lidar.period))
            frame = scan(scene, traj, MOUNTS[kind], lidar, stamp, index, rng)
            if kind == "velodyne":
                writer.write_pointcloud2(TOPICS["velodyne"], log_ns, velodyne_points(frame, rng),
                                         stamp_ns=stamp_ns, frame_id=lidar.frame_id)
            elif kind == "livox":
                writer.write_livox(TOPICS["livox"], log_ns, livox_points(frame, rng), stamp_ns=stamp_ns)
            else:
                writer.write_pointcloud2(TOPICS["ouster"], log_ns,
                                         ouster_points(frame, lidar.columns, rng),
                                         stamp_ns=stamp_ns, frame_id=lidar.frame_id, is_dense=False)
            out.frames[kind] = out.frames.get(kind, 0) + 1
    out.fixes = len(fixes.t)
    st, counts = np.unique(fixes.status, return_counts=True)
    out.status_counts = {int(a): int(b) for a, b in zip(st, counts)}
    out.length_m = traj.length
    out.seconds = time.perf_counter() - t_start
    return out


def write_campaign(dataset: str, index: int, p: Preset, seed: int, root: str,
                   nthreads: int = 0, sensors: tuple[str, ...] | None = None) -> list[RunWritten]:
    """Write the bags of every run of campaign `index` under `root` (a worker's task), with the
    frames of `sensors` (all the dataset's by default)."""
    spec = campaigns(dataset, seed)[index]
    w, scene = campaign_scene(dataset, index, seed, nthreads)
    return [write_run(w, scene, run, p, seed, Path(root), sensors) for run in spec.runs]


def sensor_pose_at(w: World, run: RunSpec, seed: int, sensor: str, t: float):
    """Where a sensor was at time t of a run (local frame), for tests and tools."""
    return sensor_pose(trajectory_of(w, run, seed), MOUNTS[sensor], t)
