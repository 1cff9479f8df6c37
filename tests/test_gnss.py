"""UTM conversion against published points, fix filtering, interpolation and sampling."""

import numpy as np
import pytest

from vinebench.data.gnss import (Drops, build_track, check_zone, interpolate, latlon_to_utm,
                                 monotonic_keep, utm_to_latlon, zone_of)
from vinebench.data.sampling import choose_time_base, distance_sample, nearest, plan_run
from vinebench.errors import DataError


@pytest.mark.parametrize("lat, lon, zone, easting, northing, tol", [
    # GeographicLib's GeoConvert documentation: "33.3 44.4" -> "38n 444140.54 3684706.36"
    (33.3, 44.4, 38, 444140.54, 3684706.36, 0.006),
    # the `utm` package's README: from_latlon(51.2, 7.5) -> (395201.3103811303, 5673135.241182375)
    (51.2, 7.5, 32, 395201.3104, 5673135.2412, 0.002),
    # on the equator at a central meridian: the false easting, zero northing
    (0.0, 3.0, 31, 500000.0, 0.0, 1e-6),
    # southern hemisphere: 10,000 km false northing (utm package: 259583.2216, 6245888.0454)
    (-33.9, 18.4, 34, 259583.2216, 6245888.0454, 0.002),
])
def test_latlon_to_utm_matches_published_points(lat, lon, zone, easting, northing, tol):
    e, n = latlon_to_utm(lat, lon, zone)
    assert abs(float(e) - easting) < tol and abs(float(n) - northing) < tol


@pytest.mark.parametrize("zone, e, n", [
    (32, 405156.7520412804, 5025041.790304738),  # TEMPO-VINE test zone centre
    (34, 663182.2045892889, 4479512.9661655035),  # BLT Ktima test zone centre
    (30, 665378.9, 5905175.8),                   # Riseholme
])
def test_utm_round_trips_to_well_below_a_millimetre(zone, e, n):
    lat, lon = utm_to_latlon(e, n, zone)
    assert zone_of(float(lat), float(lon)) == zone
    e2, n2 = latlon_to_utm(lat, lon, zone)
    assert abs(float(e2) - e) < 1e-6 and abs(float(n2) - n) < 1e-6


def test_site_coordinates_are_where_the_sites_are():
    lat, lon = utm_to_latlon(405156.7520412804, 5025041.790304738, 32)
    assert abs(float(lat) - 45.3725) < 1e-3 and abs(float(lon) - 7.7888) < 1e-3  # Agliè
    lat, lon = utm_to_latlon(663182.2045892889, 4479512.9661655035, 34)
    assert abs(float(lat) - 40.4503) < 1e-3 and abs(float(lon) - 22.9243) < 1e-3  # Epanomi


def test_zone_numbers_with_the_norway_and_svalbard_exceptions():
    assert zone_of(45.37, 7.79) == 32 and zone_of(40.45, 22.92) == 34 and zone_of(53.27, -0.52) == 30
    assert zone_of(60.0, 5.5) == 32          # south-west Norway is widened
    assert zone_of(78.0, 15.0) == 33          # Svalbard
    assert zone_of(0.0, 179.99) == 60 and zone_of(0.0, -180.0) == 1


def test_a_forced_zone_keeps_one_grid_across_a_zone_border():
    # 12.1 E is zone 33, converted in zone 32 it is east of the zone but consistent both ways
    e, n = latlon_to_utm(45.0, 12.1, 32)
    assert 740000 < float(e) < 750000  # 3.1 degrees east of the central meridian
    lat, lon = utm_to_latlon(e, n, 32)
    assert abs(float(lat) - 45.0) < 1e-9 and abs(float(lon) - 12.1) < 1e-9


def test_fixes_far_from_the_sites_zone_are_refused():
    check_zone(np.array([7.5, 8.0]), 32, "x.bag", "aglie")
    with pytest.raises(DataError, match=r"x.bag: fixes at longitude 22.9.* UTM zone 32.*--dataset"):
        check_zone(np.array([7.5, 22.9]), 32, "x.bag", "aglie")


def test_unusable_fixes_are_dropped_and_counted():
    t = np.array([0.0, 0.2, 0.4, 0.6, 0.6, 0.5, 1.0, 1.2])
    lat = np.array([45.37, 45.37, 0.0, np.nan, 45.37, 45.37, 45.37, 45.3701])
    lon = np.array([7.78, 7.78, 0.0, 7.78, 7.78, 7.78, 7.78, 7.78])
    status = np.array([2, -1, 0, 0, 0, 0, 0, 1])
    drops = Drops()
    track = build_track(t, lat, lon, status, 32, drops, "x")
    assert drops.counts == {("fix", "no fix (status < 0)"): 1, ("fix", "NaN latitude/longitude"): 1,
                            ("fix", "zero latitude/longitude"): 1,
                            ("fix", "timestamp out of order"): 1}
    assert track.t.tolist() == [0.0, 0.6, 1.0, 1.2] and track.status.tolist() == [2, 0, 0, 1]
    assert track.northing[3] - track.northing[0] == pytest.approx(11.12, abs=0.05)  # 1e-4 deg


def test_monotonic_keep_counts_duplicates_and_backward_steps():
    keep, dup, back = monotonic_keep(np.array([1, 2, 2, 3, 1, 4], dtype=np.int64))
    assert keep.tolist() == [True, True, False, True, False, True] and (dup, back) == (1, 1)


def _track(t, north, status=None):
    from vinebench.data.gnss import Track

    t = np.asarray(t, float)
    return Track(t, np.full(len(t), 100.0), np.asarray(north, float),
                 np.asarray(status if status is not None else [2] * len(t)), 32)


def test_positions_are_interpolated_and_gaps_and_edges_are_dropped():
    track = _track([0.0, 1.0, 2.0, 6.0, 7.0], [0.0, 1.0, 2.0, 6.0, 7.0], [2, 1, 2, 2, 2])
    drops = Drops()
    pos = interpolate(track, np.array([-0.5, 0.25, 1.5, 2.0, 4.0, 6.5, 7.5]), 2.0, drops)
    assert pos.valid.tolist() == [False, True, True, True, False, True, False]
    assert pos.northing[pos.valid].tolist() == [0.25, 1.5, 2.0, 6.5]
    assert pos.status[pos.valid].tolist() == [1, 1, 2, 2]  # the worse of the two fixes
    assert drops.counts == {("scan", "before the first or after the last GNSS fix"): 2,
                            ("scan", "in a GNSS gap longer than 2 s"): 1}


def test_distance_sampling_keeps_fixes_strictly_farther_than_the_step():
    north = np.arange(12) * 0.3  # 0, 0.3, ... 3.3
    assert distance_sample(np.zeros(12), north, 1.0).tolist() == [0, 4, 8]
    assert distance_sample(np.zeros(3), np.array([0.0, 1.0, 2.0]), 1.0).tolist() == [0, 2]
    # standing still (jitter below the step) keeps nothing new
    assert distance_sample(np.zeros(50), np.random.default_rng(0).normal(0, 0.05, 50), 1.0
                           ).tolist() == [0]
    assert distance_sample(np.zeros(0), np.zeros(0), 1.0).tolist() == []


def test_nearest_picks_the_closest_time_and_the_earlier_on_ties():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert nearest(t, np.array([-5.0, 0.4, 0.6, 1.5, 9.0])).tolist() == [0, 0, 1, 1, 3]


def test_time_base_prefers_header_stamps_and_falls_back_to_receive_times():
    sh, fh = np.array([10, 20]) * 10**9, np.array([5, 25]) * 10**9
    sl, fl = sh + 7, fh + 7
    assert choose_time_base(sh, sl, fh, fl, "x")[2] == "header stamps"
    ts, tf, base = choose_time_base(np.array([0, 0]), sl, fh, fl, "x")
    assert base == "receive times (header stamps are missing)" and ts.tolist() == sl.tolist()
    base = choose_time_base(sh + 10**12, sl, fh, fl, "x")[2]
    assert base == "receive times (header stamps of scans and fixes do not overlap)"
    with pytest.raises(DataError, match="do not overlap in time"):
        choose_time_base(sh + 10**12, sl + 10**12, fh, fl, "x.bag")
    with pytest.raises(DataError, match="x/gps.csv.*not of the same run"):
        choose_time_base(sh + 10**12, None, fh, None, "x/gps.csv")


def test_plan_keeps_the_nearest_scan_to_each_sampled_fix():
    # fixes at 5 Hz, 1 m/s; scans at 10 Hz shifted 0.03 s; 1 m step -> every fifth fix
    fix_ns = np.arange(0, 51) * 200_000_000 + 10**18
    scan_ns = np.arange(0, 100) * 100_000_000 + 30_000_000 + 10**18
    lat, lon = utm_to_latlon(np.full(51, 405150.0), 5025000.0 + np.arange(51) * 0.2 * 1.01, 32)
    fixes = {"header_ns": fix_ns, "log_ns": fix_ns, "status": np.full(51, 2), "lat": lat,
             "lon": lon}
    plan = plan_run(scan_ns, scan_ns, fixes, 32, 1.0, 2.0, "x")
    assert plan.ordinals.tolist() == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 99]  # last: 10.0 s
    assert np.allclose(plan.northing - 5025000.0, (plan.t_ns - 10**18) / 1e9 * 1.01, atol=1e-6)
    assert plan.drops.counts[("scan", "between samples (one every 1 m)")] == 89
    assert ("scan", "before the first or after the last GNSS fix") not in plan.drops.counts
    assert plan.time_base == "header stamps" and len(plan.track) == 51


def test_plan_refuses_a_run_without_any_usable_fix():
    fixes = {"header_ns": np.array([1, 2]) * 10**9, "log_ns": None, "status": np.array([-1, -1]),
             "lat": np.zeros(2), "lon": np.zeros(2)}
    with pytest.raises(DataError, match=r"r.bag: no usable GNSS fix on /gps/fix: all 2 fixes were "
                                        r"dropped \(no fix \(status < 0\): 2\)"):
        plan_run(np.array([1, 2]) * 10**9, None, fixes, 32, 1.0, 2.0, "r.bag", "/pts", "/gps/fix")
