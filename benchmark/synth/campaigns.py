"""Campaigns and runs of the two twins, and where each run's bag goes.

TEMPO-VINE (docs/reference.md section 6): 11 campaigns, February to October (two in June, two in July);
per campaign in the trellis section run1 (10 inter-rows, serpentine, every other one), run2 (the first 4 as run1,
then 4 more in the opposite direction), from June a run3 (the first 3 in reverse); in the pergola
section two runs on one path. Husky at about 1 m/s with a Velodyne VLP-16 on a mast and a Livox
MID360 low on the deck. BLT Ktima: 11 campaigns March to September 2022, each one recording through
5 rows and back through them in reverse; Thorvald at about 0.7 m/s with an Ouster OS1-16 at 1 m.

Bags are laid out so that the ingest's name parsing (vinebench.data.naming) reads campaign, date,
section and run from the path:
  tempo-vine/<date>/{vineyard|pergola}/<run>/rosbag2_<YYYY_MM_DD-hh_mm_ss>/   (ROS 2, MCAP)
  blt/ktima/<YYYY-MM-DD-hh-mm-ss>/<YYYY-MM-DD-hh-mm-ss>.bag                   (ROS 1)
"""

from __future__ import annotations

import calendar
import datetime as dt
from dataclasses import dataclass

import numpy as np

from vinebench.synth.sensors import Mount
from vinebench.synth.trajectory import Motion, Pass
from vinebench.synth.layout import World, world

TEMPO_DATES = ("2023-02-21", "2023-03-21", "2023-04-18", "2023-05-16", "2023-06-06", "2023-06-27",
               "2023-07-11", "2023-07-25", "2023-08-29", "2023-09-19", "2023-10-17")
BLT_DATES = ("2022-03-24", "2022-04-07", "2022-04-21", "2022-05-05", "2022-05-19", "2022-06-02",
             "2022-06-16", "2022-06-30", "2022-07-14", "2022-08-04", "2022-09-08")

# Sensor mounts per platform (robot base frame: x forward, y left, z up from the ground).
MOUNTS = {
    "velodyne": Mount((0.05, 0.0, 0.80)),
    "livox": Mount((0.28, 0.0, 0.42)),
    "ouster": Mount((0.45, 0.0, 1.00)),
}
ANTENNA = {"tempo-vine": Mount((-0.20, 0.0, 0.95)), "blt": Mount((0.0, 0.0, 1.60))}
SPEED = {"tempo-vine": 1.0, "blt": 0.7}
# How each platform drives between the rows (vinebench.synth.trajectory names the sources): a
# Clearpath Husky is 0.67 m wide and a Thorvald II in its vineyard configuration about 1 m (half
# widths rounded up to 0.5 m), so between the 2 m TEMPO-VINE rows an offset stays within 0.3 m
# and between BLT's 2.5 m rows within 0.55 m.
MOTION = {"tempo-vine": Motion(half_width=0.5), "blt": Motion(half_width=0.5)}
# run1 drives every other inter-row of the trellis (the robot turns on the headland into the next
# but one), from the one between rows 12 and 13 (x = 5 m) to the one at x = 41 m, so the runs pass
# through the three trellis test zones, whose centres lie on the real trajectories
TRELLIS_CORRIDORS = tuple(12 + 2 * k for k in range(10))
BLT_CORRIDORS = (2, 7, 12, 20, 28)


@dataclass(frozen=True)
class RunSpec:
    """One recording: a run of one campaign through one section."""

    dataset: str
    campaign_index: int
    date: str
    section: str       # "trellis" or "pergola"
    run: str           # "run1", ...
    passes: tuple[Pass, ...]
    start: float       # unix seconds of the recording's first message
    seed_key: int      # distinguishes the runs of a campaign in random streams

    @property
    def stamp(self) -> dt.datetime:
        return dt.datetime.fromtimestamp(self.start, dt.timezone.utc)

    @property
    def bag_path(self) -> str:
        """Where the bag goes, relative to the bag root."""
        s = self.stamp
        if self.dataset == "tempo-vine":
            word = "vineyard" if self.section == "trellis" else "pergola"
            return f"tempo-vine/{self.date}/{word}/{self.run}/rosbag2_{s:%Y_%m_%d-%H_%M_%S}"
        name = f"{s:%Y-%m-%d-%H-%M-%S}"
        return f"blt/ktima/{name}/{name}.bag"


@dataclass(frozen=True)
class CampaignSpec:
    dataset: str
    index: int
    date: str
    runs: tuple[RunSpec, ...]

    @property
    def month(self) -> int:
        return int(self.date[5:7])


def _passes(block, corridors, norths) -> tuple[Pass, ...]:
    out = []
    for i, north in zip(corridors, norths):
        out.append(Pass(block.corridor(i), bool(north), float(max(block.y0[i], block.y0[i + 1])),
                        float(min(block.y1[i], block.y1[i + 1])), float(block.x[i + 1] - block.x[i])))
    return tuple(out)


def tempo_runs(w: World, index: int, date: str, rng: np.random.Generator) -> tuple[RunSpec, ...]:
    trellis, pergola = w.blocks["trellis"], w.blocks["pergola"]
    c = list(TRELLIS_CORRIDORS)
    run1 = _passes(trellis, c, [k % 2 == 0 for k in range(10)])
    # run2: the first four as run1, then four more inter-rows in the opposite direction of run1
    run2 = run1[:4] + _passes(trellis, [c[7], c[6], c[5], c[4]],
                              [not (k % 2 == 0) for k in (7, 6, 5, 4)])
    # run3 (from June): the first three inter-rows in reverse
    run3 = _passes(trellis, [c[2], c[1], c[0]], [not (k % 2 == 0) for k in (2, 1, 0)])
    perg = _passes(pergola, [0, 1, 2, 3], [True, False, True, False])
    month = int(date[5:7])
    plan = [("trellis", "run1", run1), ("trellis", "run2", run2)]
    if month >= 6:
        plan.append(("trellis", "run3", run3))
    plan += [("pergola", "run1", perg), ("pergola", "run2", perg)]
    return _timed(w.dataset, index, date, plan, rng, hour=8)


def blt_runs(w: World, index: int, date: str, rng: np.random.Generator) -> tuple[RunSpec, ...]:
    block = w.blocks["trellis"]
    forward = _passes(block, BLT_CORRIDORS, [k % 2 == 0 for k in range(len(BLT_CORRIDORS))])
    back = tuple(Pass(p.x, not p.north, p.y0, p.y1, p.width) for p in reversed(forward))
    return _timed(w.dataset, index, date, [("trellis", "run1", forward + back)], rng, hour=7)


def _timed(dataset: str, index: int, date: str, plan, rng, hour: int) -> tuple[RunSpec, ...]:
    day = dt.date.fromisoformat(date)
    t = calendar.timegm((day.year, day.month, day.day, hour, 0, 0)) + float(rng.integers(0, 3600))
    runs = []
    for k, (section, run, passes) in enumerate(plan):
        runs.append(RunSpec(dataset, index, date, section, run, passes, float(int(t)), k))
        length = sum(abs(p.y1 - p.y0) + 8 for p in passes)
        t += length / SPEED[dataset] + 60 * float(rng.uniform(4, 12))
    return tuple(runs)


def campaigns(dataset: str, seed: int = 0) -> tuple[CampaignSpec, ...]:
    """Every campaign of a twin, in date order."""
    w = world(dataset, seed)
    dates = TEMPO_DATES if dataset == "tempo-vine" else BLT_DATES
    make = tempo_runs if dataset == "tempo-vine" else blt_runs
    out = []
    for i, date in enumerate(dates):
        rng = np.random.default_rng([seed, w.utm_zone, 10, i])
        out.append(CampaignSpec(dataset, i, date, make(w, i, date, rng)))
    return tuple(out)
