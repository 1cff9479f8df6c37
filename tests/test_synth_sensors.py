"""The synthetic twin's pieces: sensor geometry, world, phenology, runs, GNSS, message encoding."""

from __future__ import annotations

import numpy as np
import pytest

from vinebench.synth import geometry as g
from vinebench.synth.campaigns import BLT_DATES, TEMPO_DATES, campaigns
from vinebench.synth.gnss import FIXED, FLOAT, LOST, SINGLE, GnssModel, simulate
from vinebench.synth.phenology import phenology
from vinebench.synth.sensors import MID360, OS1_16, VLP16, Mount, scan, sensor_model
from vinebench.synth.trajectory import Trajectory, drive, plan_path
from vinebench.synth.layout import Terrain, world


def flat_terrain() -> Terrain:
    return Terrain(-200.0, -200.0, 1.0, np.zeros((401, 401)))


def standing(terrain: Terrain, x=0.0, y=0.0, yaw=0.0) -> Trajectory:
    return Trajectory(np.array([0.0, 1000.0]), np.array([x, x]), np.array([y, y]),
                      np.array([yaw, yaw]), terrain)


def wall_scene(distance: float) -> g.Scene:
    ms = g.MeshSet()
    ms.add("concrete", g.quads(np.array([[distance, 0.0, 0.0]]), np.array([[0.0, 60.0, 0.0]]),
                               np.array([[0.0, 0.0, 30.0]])))
    return g.Scene(ms)


def elevations(d: np.ndarray) -> np.ndarray:
    return np.degrees(np.arcsin(np.clip(d[:, 2], -1, 1)))


def test_vlp16_facing_a_wall_returns_its_distance_within_the_noise():
    lidar = VLP16()
    f = scan(wall_scene(10.0), standing(flat_terrain()), Mount((0.0, 0.0, 1.0)), lidar, 5.0, 0,
             np.random.default_rng(1))
    pts = f.xyz[f.valid]
    assert len(pts) > 5000                            # about a third of the turn sees the wall
    assert (pts[:, 0] > 0).all()                      # nothing behind: only the wall is there
    # every return lies on the plane x = 10 m (range noise 1.5 cm, projected onto x)
    assert np.abs(pts[:, 0] - 10.0).max() < 6 * lidar.range_sigma
    assert abs(float(np.mean(pts[:, 0])) - 10.0) < 0.003
    # the range error is the sensor's noise
    d = f.xyz[f.valid] / np.linalg.norm(f.xyz[f.valid], axis=1, keepdims=True)
    true_range = 10.0 / d[:, 0]
    err = f.range[f.valid] - true_range
    assert 0.012 < float(np.std(err)) < 0.018
    # and the wall is seen by all 16 lasers
    assert set(np.unique(f.channel[f.valid])) == set(range(16))


def test_vlp16_pattern_beams_and_azimuth_steps():
    lidar = VLP16()
    pat = lidar.pattern(0, np.random.default_rng(0))
    assert len(pat.dt) == lidar.nominal_points == 16 * 1800
    el = elevations(pat.directions)
    assert np.allclose(np.unique(np.round(el, 6)), np.arange(-15, 16, 2), atol=1e-4)
    for ring in range(16):  # ring 0 is the lowest laser, 15 the highest
        assert np.allclose(el[pat.channel == ring], -15 + 2 * ring, atol=1e-4)
    laser0 = pat.channel == 0
    az = np.unwrap(np.arctan2(pat.directions[laser0, 1], pat.directions[laser0, 0]))
    step = np.degrees(np.abs(np.diff(az)))
    assert np.allclose(step, 0.2, atol=1e-6)
    assert 0 <= pat.dt.min() and pat.dt.max() < lidar.period
    assert VLP16(azimuth_step_deg=0.4).nominal_points == 16 * 900


def test_livox_fov_points_and_non_repetitive_pattern():
    lidar = MID360()
    pats = [lidar.pattern(k, None) for k in range(10)]
    d0 = pats[0].directions
    assert len(d0) == lidar.nominal_points == 20_000
    el = elevations(np.concatenate([p.directions for p in pats]))
    assert el.min() >= -7.0 - 1e-6 and el.max() <= 52.0 + 1e-6
    assert el.min() < -6.5 and el.max() > 51.5
    az = np.degrees(np.arctan2(d0[:, 1], d0[:, 0])) % 360
    assert (np.histogram(az, bins=36, range=(0, 360))[0] > 300).all()   # all around in one frame
    assert set(np.unique(pats[0].channel)) == {0, 1, 2, 3}
    assert np.all(np.diff(pats[0].dt) >= 0) and pats[0].dt.max() < lidar.period

    def cells(ds):
        e = np.floor(elevations(ds) / 0.5)
        a = np.floor((np.degrees(np.arctan2(ds[:, 1], ds[:, 0])) % 360) / 0.5)
        return set(zip(e.astype(int), a.astype(int)))

    one = cells(d0)
    ten = cells(np.concatenate([p.directions for p in pats]))
    assert len(ten) > 3 * len(one)        # coverage grows with integration time
    assert not np.allclose(pats[1].directions, d0)


def test_ouster_os1_16_beams_and_columns():
    lidar = OS1_16()
    pat = lidar.pattern(0, None)
    assert len(pat.dt) == 16 * 1024
    el = elevations(pat.directions)
    assert np.isclose(el[pat.channel == 0], 16.6).all() and np.isclose(el[pat.channel == 15], -16.6).all()
    assert len(np.unique(pat.dt)) == 1024
    assert sensor_model("ouster", "low").columns == 512


@pytest.fixture(scope="module")
def tempo_scenes():
    from vinebench.synth.recorder import campaign_scene, trajectory_of

    out = {}
    for index in (0, 3):  # February, May
        w, scene = campaign_scene("tempo-vine", index, 0)
        run = campaigns("tempo-vine", 0)[index].runs[0]
        out[index] = (w, scene, trajectory_of(w, run, 0))
    return out


def test_scans_in_the_vineyard_and_tall_grass_hides_the_low_livox(tempo_scenes):
    from vinebench.synth.campaigns import MOUNTS

    med = {}
    for index, (w, scene, traj) in tempo_scenes.items():
        ranges, counts = [], []
        for k, t in enumerate(np.linspace(traj.start + 30, traj.start + 90, 4)):
            f = scan(scene, traj, MOUNTS["livox"], MID360(), float(t), k, np.random.default_rng(k))
            ranges.append(f.range[f.valid])
            counts.append(int(f.valid.sum()))
            v = scan(scene, traj, MOUNTS["velodyne"], VLP16(), float(t), k, np.random.default_rng(k))
            assert 12_000 < v.valid.sum() < 28_800
            # points come back in the sensor frame: the ground is about a mount height below
            low = v.xyz[v.valid & (np.linalg.norm(v.xyz, axis=1) < 6) & (v.channel == 0)]
            assert abs(float(np.percentile(low[:, 2], 10)) + 0.80) < 0.1
        assert min(counts) > 4000
        med[index] = float(np.median(np.concatenate(ranges)))
    # in May the grass is taller than the Livox (0.42 m): most of what it sees is close by
    assert med[3] < 0.6 * med[0]


def test_phenology_follows_the_season():
    feb = phenology("aglie", TEMPO_DATES[0])
    jun, sep = phenology("aglie", TEMPO_DATES[5]), phenology("aglie", TEMPO_DATES[9])
    assert feb.canopy == 0 and feb.shoots == 0 and feb.debris > 0.5
    assert jun.canopy > 0.9 and jun.canopy > sep.canopy > feb.canopy
    grass = [phenology("aglie", d).grass for d in TEMPO_DATES]
    assert int(np.argmax(grass)) == 3 and grass[3] > 0.42       # tall in May
    assert sep.leaf_removal > 0.5 and jun.leaf_removal == 0
    assert phenology("ktima", BLT_DATES[0]).canopy == 0


def test_world_is_laid_out_on_the_zone_centres():
    from vinebench.sites import BLT_ZONE_CENTRES, TEMPO_ZONE_CENTRES

    for dataset, centres in (("tempo-vine", TEMPO_ZONE_CENTRES), ("blt", BLT_ZONE_CENTRES)):
        w = world(dataset, 0)
        for spec in campaigns(dataset, 0)[:1]:
            pts = []
            for run in spec.runs:
                path = plan_path(list(run.passes))
                pts.append(path)
            xy = np.concatenate(pts)
            e, n = w.to_utm(xy[:, 0], xy[:, 1])
            for ce, cn in centres:
                inside = (np.abs(e - ce) < 10) & (np.abs(n - cn) < 10)
                assert inside.any(), f"{dataset}: no run passes near zone centre {(ce, cn)}"
    w = world("tempo-vine", 0)
    assert len(w.blocks["trellis"].x) == 39 and np.allclose(np.diff(w.blocks["trellis"].x), 2.0)
    lengths = w.blocks["trellis"].y1 - w.blocks["trellis"].y0
    assert 105 < lengths.min() and lengths.max() < 115
    assert np.allclose(np.diff(w.blocks["pergola"].x), 3.5)
    assert np.isclose(world("blt", 0).blocks["trellis"].y1 - world("blt", 0).blocks["trellis"].y0, 50, atol=1).all()


def _corridors(run):
    return [(round(p.x, 3), p.north) for p in run.passes]


def test_tempo_vine_campaigns_and_run_structure():
    specs = campaigns("tempo-vine", 0)
    assert [s.month for s in specs] == [2, 3, 4, 5, 6, 6, 7, 7, 8, 9, 10]
    for s in specs:
        runs = {(r.section, r.run): r for r in s.runs}
        expected = {("trellis", "run1"), ("trellis", "run2"), ("pergola", "run1"), ("pergola", "run2")}
        if s.month >= 6:
            expected.add(("trellis", "run3"))
        assert set(runs) == expected
        r1 = _corridors(runs["trellis", "run1"])
        r2 = _corridors(runs["trellis", "run2"])
        assert len(r1) == 10 and len(set(x for x, _ in r1)) == 10
        assert np.allclose(np.diff([x for x, _ in r1]), 4.0)          # every other inter-row
        assert r2[:4] == r1[:4]                                        # the first 4 as run1
        run1_dir = dict(r1)
        assert len(r2) == 8 and all(run1_dir[x] != north for x, north in r2[4:])  # then reversed
        assert {x for x, _ in r2[4:]} == {x for x, _ in r1[4:8]}
        if s.month >= 6:
            r3 = _corridors(runs["trellis", "run3"])
            assert [x for x, _ in r3] == [x for x, _ in r1[:3]][::-1]
            assert all(run1_dir[x] != north for x, north in r3)
        assert _corridors(runs["pergola", "run1"]) == _corridors(runs["pergola", "run2"])
        starts = [r.start for r in s.runs]
        assert starts == sorted(starts) and all(r.date == s.date for r in s.runs)


def test_blt_campaigns_traverse_and_revisit_in_reverse():
    specs = campaigns("blt", 0)
    assert len(specs) == 11 and {s.date[:4] for s in specs} == {"2022"}
    assert [s.month for s in specs][0] == 3 and specs[-1].month == 9
    for s in specs:
        (run,) = s.runs
        c = _corridors(run)
        assert len(c) == 10
        assert [x for x, _ in c[5:]] == [x for x, _ in c[:5]][::-1]
        assert all(a[1] != b[1] for a, b in zip(c[5:], c[:5][::-1]))


def test_trajectory_speed_and_terrain():
    w = world("tempo-vine", 0)
    run = campaigns("tempo-vine", 0)[0].runs[0]
    traj = drive(plan_path(list(run.passes)), w.terrain, np.random.default_rng(0), 0.0, speed=1.0)
    v = np.hypot(np.diff(traj.x), np.diff(traj.y)) / np.maximum(np.diff(traj.t), 1e-9)
    moving = v > 0.05
    assert 0.9 < float(np.median(v[moving])) < 1.06
    assert v.max() < 1.1
    assert 1100 < traj.length < 1300               # 10 inter-rows of about 110 m and the turns
    p = traj.pose_at(np.array([100.0, 200.0]))
    assert np.allclose(p["z"], w.terrain.height(p["x"], p["y"]))
    assert np.all(np.abs(p["pitch"]) < 0.1) and np.all(np.abs(p["roll"]) < 0.1)


def test_gnss_status_mix_noise_and_lost_fixes():
    n = 5 * 3600 * 3  # three hours at 5 Hz
    t = np.arange(n) / 5.0
    e = np.full(n, 405150.0) + 0.5 * t / 10
    no = np.full(n, 5025100.0)
    fx = simulate(t, e, no, np.full(n, 260.0), 32, np.random.default_rng(3), GnssModel())
    share = {s: float(np.mean(fx.status == s)) for s in (FIXED, FLOAT, SINGLE, LOST)}
    assert share[FIXED] > 0.8
    assert 0.01 < share[FLOAT] < 0.15 and 0 < share[LOST] < 0.02 and 0 < share[SINGLE] < 0.02
    lost = fx.status == LOST
    assert (fx.lat[lost] == 0).all() and (fx.lon[lost] == 0).all()
    from vinebench.data.gnss import latlon_to_utm

    ok = fx.status == FIXED
    ee, nn = latlon_to_utm(fx.lat[ok], fx.lon[ok], 32)
    err = np.hypot(ee - e[ok], nn - no[ok])
    assert 0.008 < float(np.sqrt(np.mean(err ** 2)) / np.sqrt(2)) < 0.02   # RTK: about 1.2 cm
    fl = fx.status == FLOAT
    ef, nf = latlon_to_utm(fx.lat[fl], fx.lon[fl], 32)
    assert float(np.median(np.hypot(ef - e[fl], nf - no[fl]))) > 0.05       # float: decimetres
    # outages are short: at most a few seconds
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert runs.max() <= 4.0 * 5 + 1


@pytest.mark.parametrize("ros1", [False, True])
def test_navsatfix_encoder_matches_rosbags(ros1):
    from vinebench.data import livox
    from vinebench.synth.recorder import encode_navsatfix

    ts = livox.typestore(ros1)
    T = ts.types
    sec, nsec = divmod(1677000000123456789, 10**9)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                      frame_id="gps", **({"seq": 7} if ros1 else {}))
    msg = T["sensor_msgs/msg/NavSatFix"](
        header=header, status=T["sensor_msgs/msg/NavSatStatus"](status=1, service=3),
        latitude=45.36, longitude=7.87, altitude=262.5,
        position_covariance=np.array([0.1, 0, 0, 0, 0.1, 0, 0, 0, 0.4]), position_covariance_type=2)
    want = ts.serialize_ros1(msg, "sensor_msgs/msg/NavSatFix") if ros1 else \
        ts.serialize_cdr(msg, "sensor_msgs/msg/NavSatFix")
    got = encode_navsatfix(1677000000123456789, 1, 45.36, 7.87, 262.5, (0.1, 0.1, 0.4), ros1, seq=7)
    assert bytes(want) == got
