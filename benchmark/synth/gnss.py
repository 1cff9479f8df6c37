"""GNSS fixes of a run: NavSatFix at 5 Hz with RTK noise, float episodes and short outages.

The receiver is a Markov chain over fix kinds, stepped at the fix rate:
- RTK fixed (NavSatStatus 2, GBAS): about 1.2 cm horizontal noise, 2.5 cm vertical;
- RTK float (status 1, reported as augmented): a slowly wandering bias of a few decimetres;
- lost (status -1, latitude and longitude 0, as the drivers publish it) for a second or a few;
- after an outage a few seconds of single-point fixes (status 0, about a metre) and then float
  before the fix is regained.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vinebench.data.gnss import utm_to_latlon

FIXED, FLOAT, SINGLE, LOST = 2, 1, 0, -1
SIGMA = {FIXED: (0.012, 0.025), FLOAT: (0.05, 0.1), SINGLE: (0.9, 1.8), LOST: (0.0, 0.0)}


@dataclass(frozen=True)
class GnssModel:
    rate_hz: float = 5.0
    float_per_s: float = 1 / 240.0     # RTK fixed -> float
    float_mean_s: float = 18.0
    lost_per_s: float = 1 / 420.0      # any -> lost
    lost_range_s: tuple[float, float] = (0.6, 4.0)
    single_s: float = 3.0
    float_bias_m: float = 0.25
    float_tau_s: float = 12.0


@dataclass
class Fixes:
    t: np.ndarray          # seconds
    status: np.ndarray     # int
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    sigma_h: np.ndarray    # reported standard deviations (m)
    sigma_v: np.ndarray
    easting: np.ndarray    # the true antenna position (for tests)
    northing: np.ndarray


def status_sequence(n: int, model: GnssModel, rng: np.random.Generator) -> np.ndarray:
    """The fix kind at each of n epochs."""
    dt = 1.0 / model.rate_hz
    out = np.empty(n, dtype=np.int64)
    state, left = FIXED, 0.0
    for i in range(n):
        if state == FIXED:
            u = rng.uniform()
            if u < model.lost_per_s * dt:
                state, left = LOST, rng.uniform(*model.lost_range_s)
            elif u < (model.lost_per_s + model.float_per_s) * dt:
                state, left = FLOAT, rng.exponential(model.float_mean_s) + 2.0
        else:
            left -= dt
            if state != LOST and rng.uniform() < model.lost_per_s * dt:
                state, left = LOST, rng.uniform(*model.lost_range_s)
            elif left <= 0:
                if state == LOST:
                    state, left = SINGLE, model.single_s * rng.uniform(0.5, 1.5)
                elif state == SINGLE:
                    state, left = FLOAT, rng.uniform(3.0, 10.0)
                else:
                    state = FIXED
        out[i] = state
    return out


def simulate(t: np.ndarray, easting: np.ndarray, northing: np.ndarray, altitude: np.ndarray,
             zone: int, rng: np.random.Generator, model: GnssModel = GnssModel()) -> Fixes:
    """Fixes at times t of an antenna whose true UTM position is (easting, northing, altitude)."""
    n = len(t)
    status = status_sequence(n, model, rng)
    # float bias: a first-order Gauss-Markov process, one per axis
    a = np.exp(-1.0 / (model.rate_hz * model.float_tau_s))
    drive = rng.normal(0, model.float_bias_m * np.sqrt(1 - a * a), (n, 3))
    bias = np.zeros((n, 3))
    b = rng.normal(0, model.float_bias_m, 3)
    for i in range(n):
        b = a * b + drive[i]
        bias[i] = b
    bias[:, 2] *= 1.5
    sig_h = np.array([SIGMA[int(s)][0] for s in status])
    sig_v = np.array([SIGMA[int(s)][1] for s in status])
    noise = rng.normal(0, 1, (n, 3)) * np.c_[sig_h, sig_h, sig_v]
    off = noise + np.where((status == FLOAT)[:, None], bias, 0.0) + \
        np.where((status == SINGLE)[:, None], 3 * bias, 0.0)
    e = easting + off[:, 0]
    nn = northing + off[:, 1]
    lat, lon = utm_to_latlon(e, nn, zone)
    alt = altitude + off[:, 2]
    lost = status == LOST
    lat = np.where(lost, 0.0, lat)
    lon = np.where(lost, 0.0, lon)
    alt = np.where(lost, 0.0, alt)
    rep_h = np.where(status == FLOAT, np.maximum(sig_h, model.float_bias_m), sig_h)
    rep_h = np.where(status == SINGLE, 3 * model.float_bias_m + sig_h, rep_h)
    rep_h = np.where(lost, 1e4, rep_h)
    rep_v = np.where(lost, 1e4, 2 * rep_h)
    return Fixes(np.asarray(t, float), status, lat, lon, alt, rep_h, rep_v,
                 np.asarray(easting, float), np.asarray(northing, float))
