"""Triangle-mesh primitives, built many at a time with numpy, and the ray-casting scene.

Every primitive function returns (vertices (V, 3) float64, triangles (T, 3) int64) for N objects at
once. `MeshSet` collects them per material; `Scene` puts one mesh per material into Open3D's
RaycastingScene (Embree) and answers ray casts with hit distance, material reflectivity and the
cosine of the incidence angle. Coordinates are local metres (east, north, up) around a site origin,
never UTM: Embree works in float32, which would round UTM northings to half a metre.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from vinebench.interrupts import import_whole

Mesh = tuple[np.ndarray, np.ndarray]


def _batch(verts: np.ndarray, tris: np.ndarray) -> Mesh:
    """(N, v, 3) vertices of N copies of a template with triangles (t, 3) -> one mesh."""
    n, v = verts.shape[:2]
    offsets = (np.arange(n, dtype=np.int64) * v)[:, None, None]
    return verts.reshape(-1, 3), (tris[None, :, :] + offsets).reshape(-1, 3)


def _perpendiculars(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each (unit) axis and to each other."""
    ref = np.zeros_like(axis)
    vertical = np.abs(axis[:, 2]) > 0.9
    ref[vertical, 0] = 1.0
    ref[~vertical, 2] = 1.0
    e1 = np.cross(axis, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    return e1, e2


def prisms(a: np.ndarray, b: np.ndarray, radius, sides: int = 6, caps: bool = True,
           phase=0.0) -> Mesh:
    """N straight prisms (cylinders of `sides` faces) from points a to b with the given radius:
    trunks, posts (sides=4), poles, wires, shoots, cordons."""
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    n = len(a)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    axis = b - a
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = axis / np.maximum(length, 1e-9)
    e1, e2 = _perpendiculars(axis)
    ang = 2 * np.pi * np.arange(sides) / sides + np.broadcast_to(np.asarray(phase, float), (n,))[:, None]
    ring = (np.cos(ang)[:, :, None] * e1[:, None, :] + np.sin(ang)[:, :, None] * e2[:, None, :]) \
        * radius[:, None, None]
    verts = np.concatenate([a[:, None, :] + ring, b[:, None, :] + ring], axis=1)
    j = np.arange(sides)
    k = (j + 1) % sides
    side = np.concatenate([np.stack([j, k, sides + j], 1), np.stack([k, sides + k, sides + j], 1)])
    if caps and sides >= 3:
        f = np.arange(1, sides - 1)
        bottom = np.stack([np.zeros_like(f), f + 1, f], 1)
        top = np.stack([np.full_like(f, sides), sides + f, sides + f + 1], 1)
        side = np.concatenate([side, bottom, top])
    return _batch(verts, side)


def boxes(centre: np.ndarray, half: np.ndarray, yaw=0.0) -> Mesh:
    """N boxes with the given centres, half sizes (x, y, z) and rotation about the vertical."""
    centre = np.atleast_2d(np.asarray(centre, dtype=np.float64))
    n = len(centre)
    half = np.broadcast_to(np.asarray(half, dtype=np.float64), (n, 3))
    yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (n,))
    signs = np.array([[sx, sy, sz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)], float)
    local = signs[None, :, :] * half[:, None, :]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    verts = np.stack([c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1],
                      local[..., 2]], axis=-1) + centre[:, None, :]
    tris = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                     [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return _batch(verts, tris)


def quads(centre: np.ndarray, u: np.ndarray, v: np.ndarray) -> Mesh:
    """N flat quads centre +- u +- v (leaves, roof planes, walls)."""
    centre = np.atleast_2d(np.asarray(centre, dtype=np.float64))
    u = np.atleast_2d(u)
    v = np.atleast_2d(v)
    verts = np.stack([centre - u - v, centre + u - v, centre + u + v, centre - u + v], axis=1)
    return _batch(verts, np.array([[0, 1, 2], [0, 2, 3]]))


def tufts(base: np.ndarray, height: np.ndarray, width: np.ndarray, yaw: np.ndarray,
          lean: np.ndarray) -> Mesh:
    """N grass tufts, each two crossed vertical triangles of the given height and base width."""
    base = np.atleast_2d(base)
    n = len(base)
    verts = np.empty((n, 6, 3))
    top = base + np.c_[lean, np.zeros((n, 1))]
    top[:, 2] += height
    for j, off in enumerate((0.0, np.pi / 2)):
        d = np.c_[np.cos(yaw + off), np.sin(yaw + off), np.zeros(n)] * (width / 2)[:, None]
        verts[:, 3 * j] = base - d
        verts[:, 3 * j + 1] = base + d
        verts[:, 3 * j + 2] = top
    return _batch(verts, np.array([[0, 1, 2], [3, 4, 5]]))


def heightfield(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> Mesh:
    """A grid surface z[j, i] over xs[i], ys[j], two triangles per cell."""
    gx, gy = np.meshgrid(xs, ys)
    verts = np.c_[gx.ravel(), gy.ravel(), z.ravel()]
    nx, ny = len(xs), len(ys)
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1))
    v00 = (j * nx + i).ravel()
    v10, v01, v11 = v00 + 1, v00 + nx, v00 + nx + 1
    tris = np.concatenate([np.c_[v00, v10, v11], np.c_[v00, v11, v01]])
    return verts, tris


_ICO: Mesh | None = None


def _icosphere() -> Mesh:
    """A unit icosphere subdivided once (42 vertices, 80 faces)."""
    global _ICO
    if _ICO is None:
        t = (1 + 5 ** 0.5) / 2
        v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                      [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                     float)
        f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                      [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                      [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                      [8, 6, 7], [9, 8, 1]])
        verts = list(v / np.linalg.norm(v, axis=1, keepdims=True))
        mid: dict[tuple[int, int], int] = {}

        def m(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                mid[key] = len(verts) - 1
            return mid[key]

        faces = []
        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        _ICO = (np.array(verts), np.array(faces))
    return _ICO


def blobs(centre: np.ndarray, radii: np.ndarray, rng: np.random.Generator,
          roughness: float = 0.15) -> Mesh:
    """N lumpy ellipsoids (tree crowns, bushes): an icosphere scaled by radii (N, 3), each vertex
    pushed in or out by up to `roughness` of its radius."""
    centre = np.atleast_2d(centre)
    v, f = _icosphere()
    n = len(centre)
    bump = 1 + roughness * rng.uniform(-1, 1, (n, len(v), 1))
    verts = centre[:, None, :] + v[None] * bump * np.atleast_2d(radii)[:, None, :]
    return _batch(verts, f)


def gable_roof(centre: np.ndarray, half: np.ndarray, yaw: float, eave: float, ridge: float) -> Mesh:
    """A two-plane roof with its gable triangles over a box of half sizes (hx, hy) at `centre`
    (x, y), eaves at height `eave` and the ridge (along x) at `ridge`."""
    hx, hy = half[0] + 0.3, half[1] + 0.4
    pts = np.array([[-hx, -hy, eave], [hx, -hy, eave], [hx, hy, eave], [-hx, hy, eave],
                    [-hx, 0, ridge], [hx, 0, ridge]])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    verts = pts @ rot.T + np.array([centre[0], centre[1], 0.0])
    tris = np.array([[0, 1, 5], [0, 5, 4], [2, 3, 4], [2, 4, 5], [0, 4, 3], [1, 2, 5]])
    return verts, tris


@dataclass(frozen=True)
class Material:
    name: str
    reflectivity: float      # diffuse reflectivity at 905 nm, 0..1
    spread: float = 0.15     # per-triangle relative variation
    retro: bool = False      # retro-reflector (licence plates, reflective tape)


MATERIALS: dict[str, Material] = {m.name: m for m in (
    Material("soil", 0.22), Material("gravel", 0.35), Material("grass", 0.42, 0.25),
    Material("leaf", 0.48, 0.2), Material("wood", 0.30), Material("vine", 0.24),
    Material("metal", 0.55, 0.1), Material("concrete", 0.40), Material("roof", 0.28),
    Material("bark", 0.22), Material("foliage", 0.40, 0.25), Material("paint", 0.45, 0.3),
    Material("retro", 0.95, 0.02, retro=True), Material("grape", 0.18), Material("stone", 0.33),
)}


class MeshSet:
    """Meshes collected per material."""

    def __init__(self) -> None:
        self._parts: dict[str, list[Mesh]] = defaultdict(list)

    def add(self, material: str, mesh: Mesh) -> None:
        if material not in MATERIALS:
            raise KeyError(f"unknown material {material!r}")
        if len(mesh[1]):
            self._parts[material].append(mesh)

    def extend(self, other: "MeshSet") -> None:
        for mat, parts in other._parts.items():
            self._parts[mat].extend(parts)

    def merged(self) -> dict[str, Mesh]:
        out = {}
        for mat in sorted(self._parts):
            verts, tris, base = [], [], 0
            for v, t in self._parts[mat]:
                verts.append(v)
                tris.append(t + base)
                base += len(v)
            out[mat] = (np.concatenate(verts), np.concatenate(tris))
        return out

    def triangle_count(self) -> int:
        return sum(len(t) for parts in self._parts.values() for _, t in parts)


@dataclass
class Hits:
    """Ray-cast results: distance (inf on a miss), reflectivity, |cos| of incidence, retro flag."""

    t: np.ndarray
    reflectivity: np.ndarray
    cos_incidence: np.ndarray
    retro: np.ndarray


class Scene:
    """Meshes in an Open3D RaycastingScene, one geometry per material."""

    def __init__(self, meshes: MeshSet, seed: int = 0, nthreads: int = 0):
        o3d = import_whole("open3d")
        self._o3d = o3d
        self.nthreads = int(nthreads)
        self.scene = o3d.t.geometry.RaycastingScene()
        merged = meshes.merged()
        n_geom = len(merged) + 1
        self._refl = []
        self._retro = np.zeros(n_geom, bool)
        self.triangles = 0
        rng = np.random.default_rng([seed, 7])
        for mat_name, (verts, tris) in merged.items():
            gid = self.scene.add_triangles(
                o3d.core.Tensor(np.ascontiguousarray(verts, dtype=np.float32)),
                o3d.core.Tensor(np.ascontiguousarray(tris, dtype=np.uint32)))
            mat = MATERIALS[mat_name]
            refl = mat.reflectivity * (1 + mat.spread * rng.uniform(-1, 1, len(tris)))
            assert gid == len(self._refl), "geometry ids are assigned in order"
            self._refl.append(np.clip(refl, 0.02, 1.0).astype(np.float32))
            self._retro[gid] = mat.retro
            self.triangles += len(tris)
        self._offsets = np.concatenate([[0], np.cumsum([len(r) for r in self._refl])]).astype(np.int64)
        self._refl_flat = np.concatenate(self._refl) if self._refl else np.zeros(0, np.float32)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """Cast rays (unit directions) from origins (both (N, 3), local metres)."""
        rays = np.empty((len(origins), 6), dtype=np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        ans = self.scene.cast_rays(self._o3d.core.Tensor(rays), nthreads=self.nthreads)
        t = ans["t_hit"].numpy()
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        gid = np.where(hit, gid, 0)
        pid = np.where(hit, ans["primitive_ids"].numpy().astype(np.int64), 0)
        refl = np.where(hit, self._refl_flat[self._offsets[gid] + pid] if len(self._refl_flat)
                        else 0.0, 0.0)
        normals = ans["primitive_normals"].numpy()
        cos = np.abs(np.einsum("ij,ij->i", normals, directions.astype(np.float32)))
        retro = hit & self._retro[gid]
        return Hits(t.astype(np.float64), refl.astype(np.float32), np.where(hit, cos, 0.0), retro)
