"""The two vineyards' layout: terrain, rows, vines, posts and landmarks, in local metres.

A `World` is one site laid out in local metres (east, north, up) around an origin on the real UTM
grid, so the real test-zone centres (vinebench.sites) fall on the same rows:

- TEMPO-VINE (Agliè, UTM 32): a trellis block of 39 rows about 110 m long and 2 m apart (the robot
  drives 10 inter-rows across three test zones) and, to the west, a 15 m wide pergola block of 3.5 m
  rows under an overhead canopy (the fourth zone); posts, trunks, cordons, wires; a farm building,
  a shed, a tree line, cypresses, a walnut, power poles along a gravel road, a fence, a stack of
  spare posts, and a parked vehicle that moves from campaign to campaign.
- BLT (Ktima Gerovassiliou, UTM 34): 33 rows of 50 m, 2.5 m apart, of which the robot drives 5
  (one per test zone and two between), with distinct landmarks near the boundaries: the winery
  buildings, a cypress line, olive trees, a water tank, poles, a stone wall, a tractor.

Gentle terrain relief is one height field. The meshes are built from a World by structures.py
(what persists), vegetation.py (what grows, from phenology.py for the campaign's date) and
scene.py (one campaign's whole scene).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from vinebench.sites import BLT_ZONE_CENTRES, SITE_ZONES, TEMPO_ZONE_CENTRES

@dataclass(frozen=True)
class Terrain:
    """A height field on a regular grid, with bilinear lookup."""

    x0: float
    y0: float
    res: float
    z: np.ndarray  # (ny, nx)

    @property
    def xs(self) -> np.ndarray:
        return self.x0 + self.res * np.arange(self.z.shape[1])

    @property
    def ys(self) -> np.ndarray:
        return self.y0 + self.res * np.arange(self.z.shape[0])

    def height(self, x, y) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        fx = np.clip((x - self.x0) / self.res, 0, self.z.shape[1] - 1.000001)
        fy = np.clip((y - self.y0) / self.res, 0, self.z.shape[0] - 1.000001)
        i, j = fx.astype(np.int64), fy.astype(np.int64)
        ax, ay = fx - i, fy - j
        z = self.z
        return ((1 - ay) * ((1 - ax) * z[j, i] + ax * z[j, i + 1])
                + ay * ((1 - ax) * z[j + 1, i] + ax * z[j + 1, i + 1]))

    def gradient(self, x, y, h: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
        """Slope (dz/dx, dz/dy) over a robot-sized footprint."""
        dzdx = (self.height(np.asarray(x) + h, y) - self.height(np.asarray(x) - h, y)) / (2 * h)
        dzdy = (self.height(x, np.asarray(y) + h) - self.height(x, np.asarray(y) - h)) / (2 * h)
        return dzdx, dzdy


def _terrain(rng: np.random.Generator, extent: tuple[float, float, float, float], relief: float,
             slope: tuple[float, float]) -> Terrain:
    x0, x1, y0, y1 = extent
    xs = np.arange(x0, x1 + 1e-9, 1.0)
    ys = np.arange(y0, y1 + 1e-9, 1.0)
    gx, gy = np.meshgrid(xs, ys)
    z = slope[0] * gx + slope[1] * gy
    for wavelength, amp in ((150.0, 0.55), (90.0, 0.35), (55.0, 0.22), (31.0, 0.1), (17.0, 0.04)):
        ang = rng.uniform(0, np.pi)
        k = 2 * np.pi / wavelength
        z += relief * amp * np.sin(k * (np.cos(ang) * gx + np.sin(ang) * gy) + rng.uniform(0, 2 * np.pi))
    z += rng.normal(0, 0.012, z.shape)  # clods and ruts
    return Terrain(float(xs[0]), float(ys[0]), 1.0, z)


@dataclass(frozen=True)
class Block:
    """Vine rows running north-south: row i at x[i] from y0[i] to y1[i]."""

    kind: str  # "trellis" or "pergola"
    x: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    post_spacing: float
    vine_spacing: float

    @property
    def spacing(self) -> float:
        return float(np.median(np.diff(self.x)))

    def corridor(self, i: int) -> float:
        """x of the inter-row between rows i and i + 1."""
        return float(self.x[i] + self.x[i + 1]) / 2


@dataclass
class Vines:
    """Every vine of a block: trunk foot and top, cordon, age (0 = replanted young vine)."""

    row: np.ndarray
    foot: np.ndarray
    top: np.ndarray
    young: np.ndarray
    cordon: float  # half length along the row (trellis) or across it (pergola)


@dataclass
class Posts:
    row: np.ndarray
    foot: np.ndarray
    top: np.ndarray
    end: np.ndarray           # end posts of a row
    repaired_in: np.ndarray   # campaign index from which a post stands replaced (large: never)


@dataclass
class Landmark:
    kind: str
    x: float
    y: float
    size: tuple[float, ...] = ()
    yaw: float = 0.0


@dataclass
class World:
    """One site: origin on the UTM grid, terrain, vine blocks, landmarks, vehicle spots."""

    site: str
    dataset: str
    utm_zone: int
    origin: tuple[float, float]
    altitude: float
    terrain: Terrain
    blocks: dict[str, Block]
    vines: dict[str, Vines]
    posts: dict[str, Posts]
    landmarks: list[Landmark]
    vehicle_spots: list[tuple[float, float, float]]
    vehicle_kind: str
    seed: int
    vineyard_box: tuple[float, float, float, float]
    roads: list[tuple[float, float, float, float]] = field(default_factory=list)
    grass_density: float = 12.0
    meadow_density: float = 3.0

    def to_utm(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(x) + self.origin[0], np.asarray(y) + self.origin[1]

    def to_local(self, easting, northing) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(easting) - self.origin[0], np.asarray(northing) - self.origin[1]


# ----------------------------------------------------------------------------------------- layout

def _rows_vines(block: Block, terrain: Terrain, rng: np.random.Generator) -> tuple[Vines, Posts]:
    rows, feet, tops, young = [], [], [], []
    p_rows, p_feet, p_tops, p_end = [], [], [], []
    pergola = block.kind == "pergola"
    for i, (x, y0, y1) in enumerate(zip(block.x, block.y0, block.y1)):
        n_posts = max(int(round((y1 - y0) / block.post_spacing)), 1) + 1
        py = np.linspace(y0, y1, n_posts) + np.r_[0.0, rng.normal(0, 0.12, n_posts - 2), 0.0]
        px = x + rng.normal(0, 0.025, n_posts)
        end = np.zeros(n_posts, bool)
        end[[0, -1]] = True
        height = (2.35 if pergola else 2.0) + rng.normal(0, 0.04, n_posts)
        lean = rng.normal(0, 0.025, (n_posts, 2))
        lean[0, 1] -= 0.0 if pergola else 0.2   # trellis end posts lean outward, held by anchors
        lean[-1, 1] += 0.0 if pergola else 0.2
        pz = terrain.height(px, py)
        p_rows.append(np.full(n_posts, i))
        p_feet.append(np.c_[px, py, pz - 0.05])
        p_tops.append(np.c_[px + lean[:, 0] * height, py + lean[:, 1] * height, pz + height])
        p_end.append(end)
        vy = np.arange(y0 + 0.45, y1 - 0.3, block.vine_spacing)
        vy = vy + rng.normal(0, 0.05, len(vy))
        keep = rng.uniform(0, 1, len(vy)) > 0.05     # missing vines
        vy = vy[keep]
        yng = rng.uniform(0, 1, len(vy)) < 0.06       # replanted young vines
        vx = x + rng.normal(0, 0.03, len(vy))
        vz = terrain.height(vx, vy)
        h = np.where(yng, 0.45, (1.95 if pergola else 0.8) + rng.normal(0, 0.04, len(vy)))
        lean_v = rng.normal(0, 0.04, (len(vy), 2))
        rows.append(np.full(len(vy), i))
        feet.append(np.c_[vx, vy, vz - 0.05])
        tops.append(np.c_[vx + lean_v[:, 0] * h, vy + lean_v[:, 1] * h, vz + h])
        young.append(yng)
    vines = Vines(np.concatenate(rows), np.concatenate(feet), np.concatenate(tops),
                  np.concatenate(young), 1.3 if pergola else 0.45)
    n = sum(len(r) for r in p_rows)
    repaired = np.where(rng.uniform(0, 1, n) < 0.05, rng.integers(1, 11, n), 10_000)
    posts = Posts(np.concatenate(p_rows), np.concatenate(p_feet), np.concatenate(p_tops),
                  np.concatenate(p_end), repaired)
    return vines, posts


@lru_cache(maxsize=4)
def world(dataset: str, seed: int = 0) -> World:
    """The world of a dataset twin, the same for every campaign (cached per process)."""
    if dataset == "tempo-vine":
        return _tempo(seed)
    if dataset == "blt":
        return _blt(seed)
    raise ValueError(f"no synthetic world for dataset {dataset!r}")


def _origin(centre: tuple[float, float], local: tuple[float, float]) -> tuple[float, float]:
    """The UTM position of the local origin (to the centimetre), given where a test-zone centre
    lies in the layout."""
    return round(float(centre[0] - local[0]), 2), round(float(centre[1] - local[1]), 2)


def _tempo(seed: int) -> World:
    rng = np.random.default_rng([seed, 32, 1])
    # The layout is drawn around the test zones (whose centres lie on the real trajectories): the
    # centres fall at about (17, -58), (-35, -4), (15, 58) and (40, 43) in local metres, the south
    # and north ends of the trellis rows the runs drive, the pergola, and the north-east.
    origin = _origin(TEMPO_ZONE_CENTRES[0], (16.752, -58.21))
    terrain = _terrain(rng, (-140.0, 160.0, -140.0, 140.0), 1.0, (0.004, 0.009))
    i = np.arange(39)
    trellis = Block("trellis", -20.0 + 2.0 * i, -56.0 + 0.05 * i, 57.0 - 0.08 * i, 5.5, 0.9)
    j = np.arange(5)
    pergola = Block("pergola", -42.0 + 3.5 * j, np.full(5, -55.0), np.full(5, 55.0), 4.5, 1.5)
    blocks = {"trellis": trellis, "pergola": pergola}
    vines, posts = {}, {}
    for name, block in blocks.items():
        vines[name], posts[name] = _rows_vines(block, terrain, rng)
    marks = [
        Landmark("building", -64.0, 74.0, (7.0, 4.5, 6.0, 8.2), 0.14),
        Landmark("shed", 74.0, -76.0, (2.6, 2.0, 2.8), -0.3),
        Landmark("stack", 61.0, 63.0, (2.0, 0.8, 0.6), 0.4),
        Landmark("tank", 80.0, -70.0, (1.4, 3.0)),
        Landmark("walnut", -12.0, -80.0, (4.5, 9.0)),
        Landmark("cypress", 42.0, 80.0, (1.2, 11.0)),
        Landmark("cypress", 46.5, 81.5, (1.1, 10.0)),
        Landmark("cypress", -55.0, -30.0, (1.0, 9.0)),
    ]
    for k in range(7):
        marks.append(Landmark("tree", 68.0 + rng.normal(0, 1.0), -48.0 + 15.0 * k + rng.normal(0, 2),
                              (rng.uniform(2.8, 4.2), rng.uniform(8.0, 12.0))))
    for x in (-95.0, -55.0, -15.0, 25.0, 65.0, 105.0):
        marks.append(Landmark("pole", x, -72.0 + rng.normal(0, 0.2), (9.0,)))
    marks.append(Landmark("fence", -52.0, 0.0, (-62.0, 62.0)))
    marks.append(Landmark("bins", -46.0, 62.0, (3,), 0.0))
    return World("aglie", "tempo-vine", SITE_ZONES["aglie"], origin, 262.0, terrain, blocks, vines, posts, marks,
                 [(-14.0, 65.0, 0.05), (63.0, -64.0, 1.55), (-56.0, -64.5, 0.1), (31.0, 66.0, 3.1)],
                 "van", seed, (-46.0, 60.0, -60.0, 62.0), roads=[(-140.0, 160.0, -70.5, -66.0)])


def _blt(seed: int) -> World:
    rng = np.random.default_rng([seed, 34, 1])
    # zone centres at about (32, 23), (-8, -25), (-34, 9) local: the north end of the eastmost
    # inter-row driven, the south end of the middle one, the westmost one's northern half
    origin = _origin(BLT_ZONE_CENTRES[0], (32.205, 22.966))
    terrain = _terrain(rng, (-110.0, 110.0, -100.0, 110.0), 0.5, (-0.006, 0.012))
    i = np.arange(33)
    block = Block("trellis", -40.0 + 2.5 * i, np.full(33, -28.0) + 0.03 * i, np.full(33, 22.0), 5.0, 1.1)
    vines, posts = _rows_vines(block, terrain, rng)
    marks = [
        Landmark("building", -66.0, 48.0, (14.0, 6.0, 7.0, 9.5), -0.05),
        Landmark("building", -24.0, 56.0, (5.0, 4.0, 4.5, 6.0), 0.02),
        Landmark("shed", 46.0, 42.0, (3.0, 2.5, 3.0), 0.2),
        Landmark("tank", 55.0, -12.0, (2.0, 4.5)),
        Landmark("wall", 0.0, 31.0, (43.0, 0.3, 1.1)),
    ]
    for y in np.arange(-30.0, 35.0, 4.0):
        marks.append(Landmark("cypress", -50.0 + rng.normal(0, 0.3), float(y), (rng.uniform(0.9, 1.2),
                                                                               rng.uniform(9.0, 13.0))))
    for x in np.arange(-32.0, 33.0, 8.0):
        marks.append(Landmark("olive", float(x) + rng.normal(0, 0.5), -41.0 + rng.normal(0, 0.8),
                              (rng.uniform(1.8, 2.5), rng.uniform(4.0, 5.5))))
    for y in (-45.0, -10.0, 25.0, 60.0):
        marks.append(Landmark("pole", 60.0, y, (9.5,)))
    return World("ktima", "blt", SITE_ZONES["ktima"], origin, 95.0, terrain, {"trellis": block}, {"trellis": vines},
                 {"trellis": posts}, marks, [(48.0, 36.0, 0.0), (-45.0, -37.0, 1.57), (12.0, -36.0, 0.0)],
                 "tractor", seed, (-41.0, 41.0, -29.0, 23.0), roads=[(-110.0, 110.0, 36.0, 40.0)],
                 grass_density=9.0, meadow_density=2.0)


def in_boxes(x, y, boxes) -> np.ndarray:
    inside = np.zeros(np.shape(x), bool)
    for x0, x1, y0, y1 in boxes:
        inside |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return inside
