"""Meshes of what persists: ground, vines, cordons, wires, landmarks, and the few things that change
between campaigns without growing (posts repaired a little off their old place, the parked vehicle)."""

from __future__ import annotations

import numpy as np

from vinebench.synth import geometry as g
from vinebench.synth.layout import Block, World, in_boxes


def static_meshes(w: World) -> g.MeshSet:
    """Everything that stays the same in every campaign."""
    rng = np.random.default_rng([w.seed, w.utm_zone, 2])
    ms = g.MeshSet()
    t = w.terrain
    verts, tris = g.heightfield(t.xs, t.ys, t.z)
    centre = verts[tris].mean(axis=1)
    bx0, bx1, by0, by1 = w.vineyard_box
    in_vineyard = in_boxes(centre[:, 0], centre[:, 1], [(bx0 - 6, bx1 + 6, by0 - 8, by1 + 8)])
    on_road = in_boxes(centre[:, 0], centre[:, 1], w.roads)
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


def tree(ms: g.MeshSet, x, y, z, radius, height, rng, crown: str, leafy: bool = True) -> None:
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
            tree(ms, m.x, m.y, z, r, hh, rng, m.kind)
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


def vehicle(ms: g.MeshSet, w: World, spot: tuple[float, float, float]) -> None:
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


def repaired_posts(ms: g.MeshSet, w: World, name: str, block: Block, campaign: int) -> None:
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
