"""The two vineyards as triangle meshes: structure that persists, and what each campaign changes.

A `World` is one site laid out in local metres (east, north, up) around an origin on the real UTM
grid, so the real test-zone centres (protocols/catalogue.py) fall on the same rows:

- TEMPO-VINE (Agliè, UTM 32): a trellis block of 39 rows about 110 m long and 2 m apart (the robot
  drives 10 inter-rows across three test zones) and, to the west, a 15 m wide pergola block of 3.5 m
  rows under an overhead canopy (the fourth zone); posts, trunks, cordons, wires; a farm building,
  a shed, a tree line, cypresses, a walnut, power poles along a gravel road, a fence, a stack of
  spare posts, and a parked vehicle that moves from campaign to campaign.
- BLT (Ktima Gerovassiliou, UTM 34): 33 rows of 50 m, 2.5 m apart, of which the robot drives 5
  (one per test zone and two between), with distinct landmarks near the boundaries: the winery
  buildings, a cypress line, olive trees, a water tank, poles, a stone wall, a tractor.

Gentle terrain relief is one height field. What grows (leaves, shoots, grapes, grass, pruning
debris) comes from phenology.py for the campaign's date; a few posts are repaired (replaced a
little off their old place) between campaigns and the vehicle is parked elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from vinebench.sites import BLT_ZONE_CENTRES, SITE_ZONES, TEMPO_ZONE_CENTRES
from vinebench.synth import geometry as g
from vinebench.synth.phenology import Phenology

UP = np.array([0.0, 0.0, 1.0])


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


# ------------------------------------------------------------------------------------ the meshes

def _in_boxes(x, y, boxes) -> np.ndarray:
    inside = np.zeros(np.shape(x), bool)
    for x0, x1, y0, y1 in boxes:
        inside |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return inside


def static_meshes(w: World) -> g.MeshSet:
    """Everything that stays the same in every campaign."""
    rng = np.random.default_rng([w.seed, w.utm_zone, 2])
    ms = g.MeshSet()
    t = w.terrain
    verts, tris = g.heightfield(t.xs, t.ys, t.z)
    centre = verts[tris].mean(axis=1)
    bx0, bx1, by0, by1 = w.vineyard_box
    in_vineyard = _in_boxes(centre[:, 0], centre[:, 1], [(bx0 - 6, bx1 + 6, by0 - 8, by1 + 8)])
    on_road = _in_boxes(centre[:, 0], centre[:, 1], w.roads)
    ms.add("gravel", (verts, tris[on_road]))
    ms.add("soil", (verts, tris[in_vineyard & ~on_road]))
    ms.add("grass", (verts, tris[~in_vineyard & ~on_road]))
    for name, block in w.blocks.items():
        v = w.vines[name]
        r = np.where(v.young, 0.012, rng.uniform(0.022, 0.045 if block.kind == "trellis" else 0.06,
                                                  len(v.young)))
        ms.add("vine", g.prisms(v.foot, v.top, r, sides=5, caps=False))
        old = ~v.young
        if block.kind == "trellis":
            # cordons along the fruiting wire, a little sag, and short pruned spurs
            for sgn in (-1.0, 1.0):
                end = v.top[old] + np.c_[np.zeros(old.sum()), sgn * v.cordon * rng.uniform(0.8, 1.1, old.sum()),
                                         rng.normal(0.02, 0.015, old.sum())]
                ms.add("vine", g.prisms(v.top[old], end, 0.018, sides=4, caps=False))
                for f in (0.35, 0.75):
                    base = v.top[old] + f * (end - v.top[old])
                    tip = base + np.c_[rng.normal(0, 0.03, old.sum()), rng.normal(0, 0.03, old.sum()),
                                       rng.uniform(0.06, 0.12, old.sum())]
                    ms.add("vine", g.prisms(base, tip, 0.008, sides=3, caps=False))
        else:
            # pergola: arms spreading across the rows overhead, on both sides of each trunk
            for sgn in (-1.0, 1.0):
                length = v.cordon * rng.uniform(0.7, 1.2, old.sum())
                end = v.top[old] + np.c_[sgn * length, rng.normal(0, 0.3, old.sum()),
                                         rng.normal(0.1, 0.05, old.sum())]
                ms.add("vine", g.prisms(v.top[old], end, 0.022, sides=4, caps=False))
        _wires(ms, w, name, block, rng)
    _landmarks(ms, w, rng)
    return ms


def _wires(ms: g.MeshSet, w: World, name: str, block: Block, rng) -> None:
    posts = w.posts[name]
    a_list, b_list = [], []
    if block.kind == "trellis":
        levels = ((0.0, 0.8), (-0.1, 1.15), (0.1, 1.15), (-0.12, 1.5), (0.12, 1.5), (0.0, 1.85))
    else:
        levels = ((0.0, 2.05),)
    for i in range(len(block.x)):
        sel = np.flatnonzero(posts.row == i)
        foot = posts.foot[sel]
        for dx, z in levels:
            a = foot[:-1].copy()
            b = foot[1:].copy()
            a[:, 0] += dx
            b[:, 0] += dx
            a[:, 2] += z + 0.05
            b[:, 2] += z + 0.05
            a_list.append(a)
            b_list.append(b)
        if block.kind == "trellis":
            # anchor wires of the end posts
            for k, sgn in ((sel[0], -1.0), (sel[-1], 1.0)):
                top = posts.top[k]
                anchor = posts.foot[k] + np.array([0.0, sgn * 1.6, 0.0])
                anchor[2] = w.terrain.height(anchor[0], anchor[1])
                a_list.append(top[None])
                b_list.append(anchor[None])
    if block.kind == "pergola":
        # transverse wires across the block at each post position of the first row, and three
        # longitudinal wires between each pair of rows, all at canopy height
        first = posts.foot[posts.row == 0]
        for p in first:
            for seg in range(len(block.x) - 1):
                xa, xb = block.x[seg], block.x[seg + 1]
                za = w.terrain.height(xa, p[1]) + 2.1
                zb = w.terrain.height(xb, p[1]) + 2.1
                a_list.append(np.array([[xa, p[1], za]]))
                b_list.append(np.array([[xb, p[1], zb]]))
        ys = np.arange(block.y0.min(), block.y1.max() + 1e-9, 4.5)
        for seg in range(len(block.x) - 1):
            for f in (0.25, 0.5, 0.75):
                x = block.x[seg] + f * (block.x[seg + 1] - block.x[seg])
                z = w.terrain.height(np.full(len(ys), x), ys) + 2.1
                pts = np.c_[np.full(len(ys), x), ys, z]
                a_list.append(pts[:-1])
                b_list.append(pts[1:])
    a = np.concatenate(a_list)
    b = np.concatenate(b_list)
    ms.add("metal", g.prisms(a, b, 0.006, sides=3, caps=False))


def _tree(ms: g.MeshSet, x, y, z, radius, height, rng, crown: str, leafy: bool = True) -> None:
    trunk_h = height * (0.35 if crown != "cypress" else 0.12)
    ms.add("bark", g.prisms([[x, y, z - 0.1]], [[x, y, z + trunk_h + 0.5]],
                            0.12 + 0.03 * radius, sides=7))
    if crown == "cypress":
        ms.add("foliage", g.blobs(np.array([[x, y, z + height * 0.55]]),
                                  np.array([[radius, radius, height * 0.47]]), rng, 0.1))
        return
    centre = np.array([[x, y, z + trunk_h + (height - trunk_h) / 2]])
    if leafy:
        radii = np.array([[radius, radius * rng.uniform(0.85, 1.1), (height - trunk_h) / 2]])
        ms.add("foliage", g.blobs(centre, radii, rng, 0.2))
    else:
        # bare crown: the main branches only
        k = 9
        ang = rng.uniform(0, 2 * np.pi, k)
        up = rng.uniform(0.3, 0.9, k)
        base = np.repeat(np.array([[x, y, z + trunk_h + 0.3]]), k, axis=0)
        tip = base + np.c_[np.cos(ang) * radius * 0.9, np.sin(ang) * radius * 0.9,
                           up * (height - trunk_h)]
        ms.add("bark", g.prisms(base, tip, 0.07, sides=4, caps=False))


def _landmarks(ms: g.MeshSet, w: World, rng) -> None:
    """Static boundary features. Deciduous trees are added per campaign (their crowns change)."""
    h = w.terrain.height
    for m in w.landmarks:
        z = float(h(m.x, m.y))
        if m.kind in ("building", "shed"):
            hx, hy, hz = m.size[:3]
            ms.add("concrete", g.boxes([[m.x, m.y, z - 0.3 + (hz + 0.3) / 2]], [[hx, hy, (hz + 0.3) / 2]], m.yaw))
            if m.kind == "building":
                ms.add("roof", g.gable_roof(np.array([m.x, m.y]), np.array([hx, hy]), m.yaw,
                                            z + hz, z + m.size[3]))
            else:
                ms.add("metal", g.boxes([[m.x, m.y, z + hz + 0.05]], [[hx + 0.3, hy + 0.3, 0.05]], m.yaw))
        elif m.kind == "stack":
            hx, hy, hz = m.size
            ms.add("wood", g.boxes([[m.x, m.y, z + hz]], [[hx, hy, hz]], m.yaw))
        elif m.kind == "bins":
            for k in range(int(m.size[0])):
                ms.add("paint", g.boxes([[m.x + 1.3 * k, m.y, z + 0.55]], [[0.55, 0.55, 0.55]], 0.0))
        elif m.kind == "tank":
            r, hh = m.size
            ms.add("metal", g.prisms([[m.x, m.y, z - 0.2]], [[m.x, m.y, z + hh]], r, sides=16))
        elif m.kind == "wall":
            hx, hy, hz = m.size
            xs = np.linspace(m.x - hx, m.x + hx, 22)
            for xa, xb in zip(xs[:-1], xs[1:]):
                zc = float(h((xa + xb) / 2, m.y))
                ms.add("stone", g.boxes([[(xa + xb) / 2, m.y, zc + hz / 2 - 0.1]],
                                        [[(xb - xa) / 2, hy, hz / 2 + 0.1]], 0.0))
        elif m.kind == "pole":
            (hh,) = m.size
            ms.add("wood", g.prisms([[m.x, m.y, z - 0.2]], [[m.x, m.y, z + hh]], 0.13, sides=8))
            ms.add("wood", g.boxes([[m.x, m.y, z + hh - 0.5]], [[0.06, 0.9, 0.06]], 0.0))
        elif m.kind == "fence":
            y0, y1 = m.size
            ys = np.arange(y0, y1 + 1e-9, 2.5)
            xs = m.x + rng.normal(0, 0.03, len(ys))
            zs = h(xs, ys)
            ms.add("wood", g.prisms(np.c_[xs, ys, zs - 0.1], np.c_[xs, ys, zs + 1.25], 0.04, sides=4))
            for zz in (0.5, 1.1):
                p = np.c_[xs, ys, zs + zz]
                ms.add("metal", g.prisms(p[:-1], p[1:], 0.006, sides=3, caps=False))
        elif m.kind in ("cypress", "olive"):
            r, hh = m.size
            _tree(ms, m.x, m.y, z, r, hh, rng, m.kind)
    # power lines between consecutive poles
    poles = [m for m in w.landmarks if m.kind == "pole"]
    for p, q in zip(poles[:-1], poles[1:]):
        for off in (-0.8, 0.0, 0.8):
            dx = off if abs(p.x - q.x) < abs(p.y - q.y) else 0.0
            dy = 0.0 if dx else off
            n = 12
            f = np.linspace(0, 1, n)
            xs = p.x + dx + f * (q.x - p.x)
            ys = p.y + dy + f * (q.y - p.y)
            zp = float(h(p.x, p.y)) + p.size[0] - 0.45
            zq = float(h(q.x, q.y)) + q.size[0] - 0.45
            zs = zp + f * (zq - zp) - 1.2 * np.sin(np.pi * f)
            pts = np.c_[xs, ys, zs]
            ms.add("metal", g.prisms(pts[:-1], pts[1:], 0.012, sides=3, caps=False))


def _vehicle(ms: g.MeshSet, w: World, spot: tuple[float, float, float]) -> None:
    x, y, yaw = spot
    z = float(w.terrain.height(x, y))
    c, s = np.cos(yaw), np.sin(yaw)

    def at(fx, fy):  # vehicle frame -> world
        return x + c * fx - s * fy, y + s * fx + c * fy

    if w.vehicle_kind == "van":
        ms.add("paint", g.boxes([[x, y, z + 1.15]], [[2.4, 0.95, 0.75]], yaw))
        cx, cy = at(2.2, 0.0)
        ms.add("paint", g.boxes([[cx, cy, z + 0.85]], [[0.5, 0.92, 0.45]], yaw))
        px, py = at(-2.42, 0.0)
        ms.add("retro", g.boxes([[px, py, z + 0.55]], [[0.02, 0.26, 0.06]], yaw))
        wheels = [(1.6, 0.85), (1.6, -0.85), (-1.6, 0.85), (-1.6, -0.85)]
        rad = 0.34
    else:  # tractor
        ms.add("paint", g.boxes([[x, y, z + 1.0]], [[1.2, 0.55, 0.35]], yaw))
        cx, cy = at(-0.5, 0.0)
        ms.add("metal", g.boxes([[cx, cy, z + 1.9]], [[0.6, 0.6, 0.55]], yaw))
        wheels = [(-0.8, 0.85), (-0.8, -0.85), (1.0, 0.75), (1.0, -0.75)]
        rad = 0.6
    for fx, fy in wheels:
        wx, wy = at(fx, fy)
        ox, oy = -s * 0.13, c * 0.13
        r = rad if w.vehicle_kind == "van" or fx < 0 else 0.42
        ms.add("paint", g.prisms([[wx - ox, wy - oy, z + r]], [[wx + ox, wy + oy, z + r]], r, sides=10))


def campaign_meshes(w: World, pheno: Phenology, campaign: int) -> g.MeshSet:
    """What campaign number `campaign` (0-based) adds: vegetation of its date, posts as repaired
    by then, deciduous tree crowns, the parked vehicle."""
    rng = np.random.default_rng([w.seed, w.utm_zone, 3, campaign])
    ms = g.MeshSet()
    for name, block in w.blocks.items():
        _posts(ms, w, name, block, campaign)
        if block.kind == "trellis":
            _trellis_canopy(ms, w.vines[name], pheno, rng)
        else:
            _pergola_canopy(ms, w, block, w.vines[name], pheno, rng)
    _grass(ms, w, pheno, rng)
    _debris(ms, w, pheno, rng)
    leafy = pheno.canopy > 0.25
    tree_rng = np.random.default_rng([w.seed, w.utm_zone, 4])  # the same trees every campaign
    for m in w.landmarks:
        if m.kind in ("tree", "walnut"):
            r, hh = m.size
            _tree(ms, m.x, m.y, float(w.terrain.height(m.x, m.y)), r * (0.8 + 0.2 * pheno.canopy),
                  hh, tree_rng, "tree", leafy)
    spot_rng = np.random.default_rng([w.seed, w.utm_zone, 5, campaign])
    k = int(spot_rng.integers(0, len(w.vehicle_spots) + 1))
    if k < len(w.vehicle_spots):
        x, y, yaw = w.vehicle_spots[k]
        _vehicle(ms, w, (x + spot_rng.normal(0, 0.4), y + spot_rng.normal(0, 0.4),
                         yaw + spot_rng.normal(0, 0.08)))
    return ms


def _posts(ms: g.MeshSet, w: World, name: str, block: Block, campaign: int) -> None:
    p = w.posts[name]
    foot, top = p.foot.copy(), p.top.copy()
    fixed = p.repaired_in <= campaign
    if fixed.any():
        rng = np.random.default_rng([w.seed, w.utm_zone, 6])
        shift = rng.normal(0, 0.12, (len(foot), 2))
        foot[fixed, :2] += shift[fixed]
        top[fixed, :2] = foot[fixed, :2] + rng.normal(0, 0.03, (int(fixed.sum()), 2))
    radius = 0.07 if block.kind == "pergola" else 0.055
    ms.add("wood", g.prisms(foot, top, np.where(p.end, radius * 1.3, radius), sides=4,
                            phase=np.pi / 4))


def _random_frames(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal in-plane vectors of randomly oriented flat things (leaves)."""
    normal = rng.normal(0, 1, (n, 3))
    normal[:, 2] *= 0.7
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    u, v = g._perpendiculars(normal)
    ang = rng.uniform(0, 2 * np.pi, n)[:, None]
    return np.cos(ang) * u + np.sin(ang) * v, -np.sin(ang) * u + np.cos(ang) * v


def _trellis_canopy(ms: g.MeshSet, v: Vines, ph: Phenology, rng) -> None:
    old = np.flatnonzero(~v.young)
    tops = v.top[old]
    n_v = len(old)
    if ph.shoots > 0.02 and ph.canopy < 0.85:
        k = 8
        base = np.repeat(tops, k, axis=0)
        base[:, 1] += rng.uniform(-v.cordon, v.cordon, len(base))
        length = ph.shoots * rng.uniform(0.6, 1.1, len(base))
        lean = rng.normal(0, 0.25, (len(base), 2))
        tip = base + np.c_[lean * length[:, None], length]
        tip[:, 2] = np.minimum(tip[:, 2], base[:, 2] + 1.15)
        ms.add("vine", g.prisms(base, tip, 0.006, sides=3, caps=False))
    n_leaf = int(round(ph.canopy * 48))
    if n_leaf:
        owner = np.repeat(np.arange(n_v), n_leaf)
        m = len(owner)
        height = np.maximum(ph.shoots, 0.1) * np.sqrt(rng.uniform(0.02, 1.0, m))
        width = 0.1 + 0.22 * ph.canopy
        pos = tops[owner] + np.c_[np.clip(rng.normal(0, width / 2, m), -0.4, 0.4),
                                  rng.uniform(-v.cordon - 0.1, v.cordon + 0.1, m),
                                  height + 0.04]
        pos[:, 2] = np.minimum(pos[:, 2], tops[owner, 2] + 1.15)  # hedged at about 1.95 m
        fruit_zone = height < 0.35
        keep = ~(fruit_zone & (rng.uniform(0, 1, m) < ph.leaf_removal))
        pos = pos[keep]
        size = (0.07 + 0.055 * min(ph.canopy * 1.4, 1.0)) * rng.uniform(0.8, 1.2, len(pos))
        u, w_ = _random_frames(len(pos), rng)
        ms.add("leaf", g.quads(pos, u * size[:, None], w_ * size[:, None]))
    if ph.grapes > 0.005:
        owner = np.repeat(np.arange(n_v), 4)
        pos = tops[owner] + np.c_[rng.normal(0, 0.07, len(owner)),
                                  rng.uniform(-v.cordon, v.cordon, len(owner)),
                                  -rng.uniform(0.02, 0.12, len(owner))]
        _grapes(ms, pos, ph.grapes, rng)


def _grapes(ms: g.MeshSet, pos: np.ndarray, size: float, rng) -> None:
    """Hanging grape clusters: small three-sided prisms."""
    drop = np.array([0.0, 0.0, size * 0.7])
    ms.add("grape", g.prisms(pos + drop * 0.3, pos - drop, size * 0.4, sides=3, caps=True,
                             phase=rng.uniform(0, np.pi, len(pos))))


def _pergola_canopy(ms: g.MeshSet, w: World, block: Block, v: Vines, ph: Phenology, rng) -> None:
    x0, x1 = block.x[0] - 0.6, block.x[-1] + 0.6
    y0, y1 = block.y0.min(), block.y1.max()
    area = (x1 - x0) * (y1 - y0)
    n = int(ph.canopy * 30 * area)
    if n:
        x = rng.uniform(x0, x1, n)
        y = rng.uniform(y0, y1, n)
        z = w.terrain.height(x, y) + 2.0 + rng.uniform(-0.05, 0.15 + 0.45 * ph.canopy, n)
        # a few shoots hang down between the rows
        hang = rng.uniform(0, 1, n) < 0.08
        z[hang] -= rng.uniform(0.1, 0.5, int(hang.sum()))
        size = (0.07 + 0.055 * min(ph.canopy * 1.4, 1.0)) * rng.uniform(0.8, 1.2, n)
        u, w_ = _random_frames(n, rng)
        ms.add("leaf", g.quads(np.c_[x, y, z], u * size[:, None], w_ * size[:, None]))
    if ph.shoots > 0.02 and ph.canopy < 0.85:
        old = np.flatnonzero(~v.young)
        base = np.repeat(v.top[old], 6, axis=0)
        base[:, 0] += rng.uniform(-v.cordon, v.cordon, len(base))
        length = ph.shoots * rng.uniform(0.5, 1.0, len(base))
        tip = base + np.c_[rng.normal(0, 0.3, (len(base), 2)) * length[:, None], 0.3 * length]
        ms.add("vine", g.prisms(base, tip, 0.006, sides=3, caps=False))
    if ph.grapes > 0.005:
        old = np.flatnonzero(~v.young)
        owner = np.repeat(old, 8)
        pos = v.top[owner] + np.c_[rng.uniform(-1.4, 1.4, len(owner)), rng.normal(0, 0.3, len(owner)),
                                   -rng.uniform(0.1, 0.3, len(owner))]
        _grapes(ms, pos, ph.grapes, rng)


def _patchiness(x, y, seed: int) -> np.ndarray:
    """A smooth 0.5..1.5 field: grass grows unevenly (the same pattern every campaign)."""
    rng = np.random.default_rng([seed, 9])
    f = np.ones_like(x)
    for wl, amp in ((23.0, 0.25), (9.0, 0.15), (4.0, 0.1)):
        a = rng.uniform(0, np.pi)
        f += amp * np.sin(2 * np.pi / wl * (np.cos(a) * x + np.sin(a) * y) + rng.uniform(0, 6.3))
    return np.clip(f, 0.4, 1.6)


def _grass(ms: g.MeshSet, w: World, ph: Phenology, rng) -> None:
    bx0, bx1, by0, by1 = w.vineyard_box
    inner = (bx0 - 5, bx1 + 5, by0 - 7, by1 + 7)
    outer = (bx0 - 30, bx1 + 30, by0 - 30, by1 + 30)
    for box, density, meadow in ((inner, w.grass_density, False), (outer, w.meadow_density, True)):
        area = (box[1] - box[0]) * (box[3] - box[2])
        n = int(area * density * ph.grass_cover)
        x = rng.uniform(box[0], box[1], n)
        y = rng.uniform(box[2], box[3], n)
        if meadow:
            keep = ~_in_boxes(x, y, [inner]) & ~_in_boxes(x, y, w.roads)
        else:
            keep = ~_in_boxes(x, y, w.roads)
            for block in w.blocks.values():
                # the strip under each row is weeded: little grass there
                k = np.clip(np.searchsorted(block.x, x), 1, len(block.x) - 1)
                dist = np.minimum(np.abs(x - block.x[k - 1]), np.abs(x - block.x[k]))
                under = (dist < 0.3) & (y > block.y0.min()) & (y < block.y1.max()) & \
                    (x > block.x[0] - 1) & (x < block.x[-1] + 1)
                keep &= ~under | (rng.uniform(0, 1, n) < 0.25)
        x, y = x[keep], y[keep]
        m = len(x)
        if not m:
            continue
        patch = _patchiness(x, y, w.seed)
        base_h = max(ph.grass, 0.18) if meadow else ph.grass
        height = base_h * patch * rng.uniform(0.6, 1.25, m)
        z = w.terrain.height(x, y) - 0.02
        width = rng.uniform(0.12, 0.26, m)
        lean = rng.normal(0, 0.25, (m, 2)) * height[:, None]
        ms.add("grass", g.tufts(np.c_[x, y, z], height, width, rng.uniform(0, np.pi, m), lean))


def _debris(ms: g.MeshSet, w: World, ph: Phenology, rng) -> None:
    if ph.debris <= 0.02:
        return
    for name, block in w.blocks.items():
        v = w.vines[name]
        k = int(round(3 * ph.debris))
        if not k:
            continue
        base = np.repeat(v.foot, k, axis=0)
        base[:, 0] += rng.choice([-1.0, 1.0], len(base)) * rng.uniform(0.2, block.spacing / 2 - 0.2, len(base))
        base[:, 1] += rng.uniform(-0.5, 0.5, len(base))
        base[:, 2] = w.terrain.height(base[:, 0], base[:, 1]) + 0.02
        ang = rng.uniform(0, 2 * np.pi, len(base))
        length = rng.uniform(0.3, 0.9, len(base))
        tip = base + np.c_[np.cos(ang) * length, np.sin(ang) * length, rng.uniform(0, 0.06, len(base))]
        ms.add("vine", g.prisms(base, tip, 0.007, sides=3, caps=False))


def scene_meshes(w: World, pheno: Phenology, campaign: int) -> g.MeshSet:
    ms = g.MeshSet()
    ms.extend(static_meshes(w))
    ms.extend(campaign_meshes(w, pheno, campaign))
    return ms
