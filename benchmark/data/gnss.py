"""GNSS fixes: latitude/longitude to UTM, fix filtering, and positions at scan times.

The UTM conversion is the Krüger series to sixth order in the third flattening (Karney, "Transverse
Mercator with an accuracy of a few nanometers", J. Geodesy 2011), on WGS84, vectorised with numpy.
Within a zone (and a few degrees beyond it) it is accurate to well below a millimetre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vinebench.errors import DataError

# WGS84
_A = 6378137.0
_F = 1 / 298.257223563
_K0 = 0.9996
_E0 = 500000.0
_N0_SOUTH = 10000000.0
_N = _F / (2 - _F)
_E = np.sqrt(_F * (2 - _F))
_RECT = _A / (1 + _N) * (1 + _N**2 / 4 + _N**4 / 64 + _N**6 / 256)
_ALPHA = (
    _N / 2 - 2 * _N**2 / 3 + 5 * _N**3 / 16 + 41 * _N**4 / 180 - 127 * _N**5 / 288
    + 7891 * _N**6 / 37800,
    13 * _N**2 / 48 - 3 * _N**3 / 5 + 557 * _N**4 / 1440 + 281 * _N**5 / 630
    - 1983433 * _N**6 / 1935360,
    61 * _N**3 / 240 - 103 * _N**4 / 140 + 15061 * _N**5 / 26880 + 167603 * _N**6 / 181440,
    49561 * _N**4 / 161280 - 179 * _N**5 / 168 + 6601661 * _N**6 / 7257600,
    34729 * _N**5 / 80640 - 3418889 * _N**6 / 1995840,
    212378941 * _N**6 / 319334400,
)
_BETA = (
    _N / 2 - 2 * _N**2 / 3 + 37 * _N**3 / 96 - _N**4 / 360 - 81 * _N**5 / 512
    + 96199 * _N**6 / 604800,
    _N**2 / 48 + _N**3 / 15 - 437 * _N**4 / 1440 + 46 * _N**5 / 105 - 1118711 * _N**6 / 3870720,
    17 * _N**3 / 480 - 37 * _N**4 / 840 - 209 * _N**5 / 4480 + 5569 * _N**6 / 90720,
    4397 * _N**4 / 161280 - 11 * _N**5 / 504 - 830251 * _N**6 / 7257600,
    4583 * _N**5 / 161280 - 108847 * _N**6 / 3991680,
    20648693 * _N**6 / 638668800,
)

# NavSatStatus values (sensor_msgs/NavSatStatus).
STATUS_NO_FIX = -1
STATUS_FIX = 0
STATUS_SBAS = 1
STATUS_GBAS = 2


def zone_of(lat: float, lon: float) -> int:
    """The standard UTM zone number of a point, with the Norway and Svalbard exceptions."""
    lon = (float(lon) + 180.0) % 360.0 - 180.0
    zone = int((lon + 180.0) // 6.0) + 1
    if 56.0 <= lat < 64.0 and 3.0 <= lon < 12.0:
        zone = 32
    if 72.0 <= lat < 84.0 and lon >= 0.0:
        if lon < 9.0:
            zone = 31
        elif lon < 21.0:
            zone = 33
        elif lon < 33.0:
            zone = 35
        elif lon < 42.0:
            zone = 37
    return min(zone, 60)


def central_meridian(zone: int) -> float:
    return (zone - 1) * 6.0 - 180.0 + 3.0


def latlon_to_utm(lat, lon, zone: int) -> tuple[np.ndarray, np.ndarray]:
    """(easting, northing) in metres of WGS84 latitude/longitude (degrees) in the given UTM zone.

    The zone is forced, so points of one dataset share one grid even across a zone border. Points
    south of the equator get the 10,000 km false northing.
    """
    if not 1 <= int(zone) <= 60:
        raise ValueError(f"UTM zone {zone} is not in 1..60")
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    phi = np.radians(lat)
    lam = np.radians((lon - central_meridian(int(zone)) + 180.0) % 360.0 - 180.0)
    sphi = np.sin(phi)
    tau_c = np.sinh(np.arctanh(sphi) - _E * np.arctanh(_E * sphi))  # tangent of conformal latitude
    xi_p = np.arctan2(tau_c, np.cos(lam))
    eta_p = np.arctanh(np.sin(lam) / np.sqrt(1 + tau_c**2))
    xi = xi_p.copy()
    eta = eta_p.copy()
    for j, a in enumerate(_ALPHA, start=1):
        xi += a * np.sin(2 * j * xi_p) * np.cosh(2 * j * eta_p)
        eta += a * np.cos(2 * j * xi_p) * np.sinh(2 * j * eta_p)
    easting = _E0 + _K0 * _RECT * eta
    northing = _K0 * _RECT * xi
    northing = np.where(lat < 0, northing + _N0_SOUTH, northing)
    return easting, northing


def utm_to_latlon(easting, northing, zone: int, northern: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(latitude, longitude) in degrees of UTM coordinates in the given zone (inverse of
    latlon_to_utm); used to write fixes of synthetic trajectories laid out in UTM."""
    easting = np.asarray(easting, dtype=np.float64)
    northing = np.asarray(northing, dtype=np.float64)
    n = northing if northern else northing - _N0_SOUTH
    xi = n / (_K0 * _RECT)
    eta = (easting - _E0) / (_K0 * _RECT)
    xi_p = xi.copy()
    eta_p = eta.copy()
    for j, b in enumerate(_BETA, start=1):
        xi_p -= b * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        eta_p -= b * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
    tau_p = np.sin(xi_p) / np.sqrt(np.sinh(eta_p) ** 2 + np.cos(xi_p) ** 2)
    lam = np.arctan2(np.sinh(eta_p), np.cos(xi_p))
    # Newton's method for the geographic latitude tangent tau from the conformal one tau_p.
    e2 = _E**2
    tau = tau_p.copy()
    for _ in range(5):
        sigma = np.sinh(_E * np.arctanh(_E * tau / np.sqrt(1 + tau**2)))
        tau_i = tau * np.sqrt(1 + sigma**2) - sigma * np.sqrt(1 + tau**2)
        tau = tau + (tau_p - tau_i) / np.sqrt(1 + tau_i**2) * (1 + (1 - e2) * tau**2) / (
            (1 - e2) * np.sqrt(1 + tau**2))
    lat = np.degrees(np.arctan(tau))
    lon = np.degrees(lam) + central_meridian(int(zone))
    return lat, lon


def check_zone(lon: np.ndarray, zone: int, where: str, site: str) -> None:
    """Refuse fixes that lie far outside the zone their site uses (a wrong --dataset, say)."""
    if len(lon) == 0:
        return
    off = np.abs((np.asarray(lon) - central_meridian(zone) + 180.0) % 360.0 - 180.0)
    worst = float(off.max())
    if worst > 9.0:
        lon_bad = float(np.asarray(lon)[int(off.argmax())])
        raise DataError(f"{where}: fixes at longitude {lon_bad:.4f} are {worst:.1f} degrees from "
                        f"the central meridian of UTM zone {zone}, the zone of site {site!r}: "
                        "check --dataset, or set the site in a --mapping file")


@dataclass
class Drops:
    """Counts of what was dropped and why, in the order first seen."""

    counts: dict[tuple[str, str], int] = field(default_factory=dict)

    def add(self, what: str, reason: str, n: int) -> None:
        if n:
            self.counts[(what, reason)] = self.counts.get((what, reason), 0) + int(n)

    def total(self, what: str) -> int:
        return sum(v for (w, _), v in self.counts.items() if w == what)


@dataclass(frozen=True)
class Track:
    """Valid fixes of one run, in time order, in UTM."""

    t: np.ndarray          # seconds, strictly increasing
    easting: np.ndarray
    northing: np.ndarray
    status: np.ndarray     # int
    zone: int

    def __len__(self) -> int:
        return len(self.t)


def monotonic_keep(t: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Mask of times that are strictly later than every earlier kept one, plus the counts of
    duplicates and of out-of-order times that were dropped (int or float times)."""
    t = np.asarray(t)
    if len(t) == 0:
        return np.zeros(0, bool), 0, 0
    prev = np.empty_like(t)
    prev[1:] = np.maximum.accumulate(t)[:-1]
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = t[1:] > prev[1:]
    dup = int(np.sum(t[1:] == prev[1:]))
    return keep, dup, int(len(t) - keep.sum() - dup)


def build_track(t, lat, lon, status, zone: int, drops: Drops, where: str) -> Track:
    """Drop unusable fixes (counted in `drops`) and convert the rest to UTM in `zone`."""
    t = np.asarray(t, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    status = np.asarray(status, dtype=np.int64)
    no_fix = status < 0
    bad = ~(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(t)) & ~no_fix
    zero = (lat == 0) & (lon == 0) & ~no_fix & ~bad
    out_of_range = (np.abs(lat) > 90) | (np.abs(lon) > 180)
    out_of_range &= ~no_fix & ~bad & ~zero
    drops.add("fix", "no fix (status < 0)", int(no_fix.sum()))
    drops.add("fix", "NaN latitude/longitude", int(bad.sum()))
    drops.add("fix", "zero latitude/longitude", int(zero.sum()))
    drops.add("fix", "latitude/longitude out of range", int(out_of_range.sum()))
    ok = ~(no_fix | bad | zero | out_of_range)
    t, lat, lon, status = t[ok], lat[ok], lon[ok], status[ok]
    keep, dup, back = monotonic_keep(t)
    drops.add("fix", "duplicate timestamp", dup)
    drops.add("fix", "timestamp out of order", back)
    t, lat, lon, status = t[keep], lat[keep], lon[keep], status[keep]
    e, n = latlon_to_utm(lat, lon, zone)
    return Track(t, np.asarray(e), np.asarray(n), status, zone)


@dataclass(frozen=True)
class Positions:
    """Scan positions interpolated on a track; `valid` marks scans that got one."""

    easting: np.ndarray
    northing: np.ndarray
    status: np.ndarray
    valid: np.ndarray


def interpolate(track: Track, t_scan: np.ndarray, max_gap: float, drops: Drops) -> Positions:
    """Linear interpolation of the track at scan times. Scans before the first fix, after the last,
    or between two fixes more than `max_gap` seconds apart get no position (counted)."""
    t_scan = np.asarray(t_scan, dtype=np.float64)
    m = len(t_scan)
    e = np.full(m, np.nan)
    n = np.full(m, np.nan)
    st = np.full(m, STATUS_NO_FIX, dtype=np.int64)
    if len(track) == 0:
        drops.add("scan", "no usable GNSS fix", m)
        return Positions(e, n, st, np.zeros(m, bool))
    i = np.searchsorted(track.t, t_scan, side="left")
    outside = (t_scan < track.t[0]) | (t_scan > track.t[-1])
    hi = np.clip(i, 0, len(track) - 1)
    lo = np.clip(i - 1, 0, len(track) - 1)
    exact = (hi < len(track)) & (track.t[hi] == t_scan)
    lo = np.where(exact, hi, lo)
    gap = (track.t[hi] - track.t[lo]) > max_gap
    gap &= ~outside
    valid = ~outside & ~gap
    dt = track.t[hi] - track.t[lo]
    w = np.where(dt > 0, (t_scan - track.t[lo]) / np.where(dt > 0, dt, 1.0), 0.0)
    e_all = track.easting[lo] + w * (track.easting[hi] - track.easting[lo])
    n_all = track.northing[lo] + w * (track.northing[hi] - track.northing[lo])
    e[valid] = e_all[valid]
    n[valid] = n_all[valid]
    st[valid] = np.minimum(track.status[lo], track.status[hi])[valid]
    drops.add("scan", "before the first or after the last GNSS fix", int(outside.sum()))
    drops.add("scan", f"in a GNSS gap longer than {max_gap:g} s", int(gap.sum()))
    return Positions(e, n, st, valid)
