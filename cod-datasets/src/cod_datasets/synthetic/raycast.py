"""Vectorized ray casting against the generator's primitives (both the LiDAR and the camera use it).

Rays come as a 2-D grid ``dirs (R, C, 3)`` sharing one origin (the sensor), in the rig frame.
A :class:`HitBuffer` holds, per ray, the nearest hit so far: the ray parameter ``t`` (distance
along ``dirs``; ``inf`` for no hit), the primitive index (``NO_HIT`` / ``GROUND`` or ≥ 0) and a
face code. Primitives are cast one at a time over a rectangular window of the grid (their culled
footprint), so every numpy call works on a view and the cost is the sum of the windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cod_datasets.synthetic.primitives import BOX, CYLINDER, ELLIPSOID, FrozenPrimitives

NO_HIT = -1
GROUND = -2
_EPS = 1e-3


@dataclass(kw_only=True)
class HitBuffer:
    """Nearest hits of a ray grid: ``t (R, C) float32``, ``prim (R, C) int32``, ``face (R, C) int8``."""

    t: np.ndarray
    prim: np.ndarray
    face: np.ndarray

    @classmethod
    def empty(cls, shape: tuple[int, int]) -> HitBuffer:
        return cls(
            t=np.full(shape, np.inf, np.float32),
            prim=np.full(shape, NO_HIT, np.int32),
            face=np.zeros(shape, np.int8),
        )


def cast_ground(buf: HitBuffer, origin: np.ndarray, dirs: np.ndarray, ground_z: float) -> None:
    """Intersect every ray with the ground plane ``z = ground_z`` (rays pointing down only)."""
    dz = dirs[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((ground_z - origin[2]) / dz).astype(np.float32)
    hit = (dz < 0) & (t > _EPS) & (t < buf.t)
    buf.t[hit] = t[hit]
    buf.prim[hit] = GROUND
    buf.face[hit] = 0


def _box(o: np.ndarray, dx, dy, dz, half: np.ndarray):
    with np.errstate(divide="ignore", invalid="ignore"):
        near, far = [], []
        for oc, dc, h in ((o[0], dx, half[0]), (o[1], dy, half[1]), (o[2], dz, half[2])):
            inv = 1.0 / dc
            t1 = (-h - oc) * inv
            t2 = (h - oc) * inv
            near.append(np.minimum(t1, t2))
            far.append(np.maximum(t1, t2))
        tn = np.maximum(np.maximum(near[0], near[1]), near[2])
        tf = np.minimum(np.minimum(far[0], far[1]), far[2])
        hit = (tf >= tn) & (tn > _EPS)
    face = np.where(near[0] >= tn, 0, np.where(near[1] >= tn, 1, 2)).astype(np.int8)
    return np.where(hit, tn, np.inf).astype(np.float32), face


def _cylinder(o: np.ndarray, dx, dy, dz, size: np.ndarray):
    r, r_in, hz = size
    a = dx * dx + dy * dy
    b = o[0] * dx + o[1] * dy
    c = o[0] * o[0] + o[1] * o[1] - r * r
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        side_ok = (disc >= 0) & (t_side > _EPS) & (np.abs(o[2] + t_side * dz) <= hz)
        t_cap = (-np.sign(dz) * hz - o[2]) / dz
    x = o[0] + t_cap * dx
    y = o[1] + t_cap * dy
    rr = x * x + y * y
    cap_ok = (t_cap > _EPS) & (rr <= r * r) & (rr >= r_in * r_in)
    t_side = np.where(side_ok, t_side, np.inf)
    t_cap = np.where(cap_ok, t_cap, np.inf)
    use_cap = t_cap < t_side
    return np.where(use_cap, t_cap, t_side).astype(np.float32), use_cap.astype(np.int8)


def _ellipsoid(o: np.ndarray, dx, dy, dz, size: np.ndarray):
    ox, oy, oz = o / size
    ux, uy, uz = dx / size[0], dy / size[1], dz / size[2]
    a = ux * ux + uy * uy + uz * uz
    b = ox * ux + oy * uy + oz * uz
    c = ox * ox + oy * oy + oz * oz - 1.0
    disc = b * b - a * c
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    hit = (disc >= 0) & (t > _EPS)
    return np.where(hit, t, np.inf).astype(np.float32), np.zeros(t.shape, np.int8)


_INTERSECT = {BOX: _box, CYLINDER: _cylinder, ELLIPSOID: _ellipsoid}


def cast_primitive(
    buf: HitBuffer,
    origin: np.ndarray,
    dirs: np.ndarray,
    prims: FrozenPrimitives,
    index: int,
    rows: slice,
    cols: slice,
) -> np.ndarray:
    """Intersect primitive ``index`` with the rays ``dirs[rows, cols]`` and keep the nearer hits.

    Returns:
        (h, w) bool — where the primitive is hit at all (before the depth test), for masks of an
        object as if nothing stood in front of it.
    """
    d = dirs[rows, cols]
    R = prims.rot[index].astype(np.float32)
    o_local = (R.T @ (origin - prims.center[index])).astype(np.float32)
    dx = d[..., 0] * R[0, 0] + d[..., 1] * R[1, 0] + d[..., 2] * R[2, 0]
    dy = d[..., 0] * R[0, 1] + d[..., 1] * R[1, 1] + d[..., 2] * R[2, 1]
    dz = d[..., 0] * R[0, 2] + d[..., 1] * R[1, 2] + d[..., 2] * R[2, 2]
    size = prims.size[index].astype(np.float32)
    t, face = _INTERSECT[int(prims.kind[index])](o_local, dx, dy, dz, size)
    t_view = buf.t[rows, cols]
    better = t < t_view
    t_view[better] = t[better]
    buf.prim[rows, cols][better] = index
    buf.face[rows, cols][better] = face[better]
    return np.isfinite(t)


@dataclass(kw_only=True)
class PrimitiveHits:
    """The rays a primitive won: flat grid indices ``at (n,)``, local points ``local (n, 3)``,
    face codes ``face (n,)`` and rig-frame hit points ``point (n, 3)``."""

    index: int
    at: np.ndarray
    local: np.ndarray
    face: np.ndarray
    point: np.ndarray


@dataclass(kw_only=True)
class SurfaceGrid:
    """Geometry of the hits of a ray grid, as flat arrays over all R × C rays.

    Rays without a hit hold zeros (``hit`` is False there).

    Attributes:
        hit: (R*C,) bool.
        prim: (R*C,) primitive index, ``GROUND`` or ``NO_HIT``.
        face: (R*C,) face code.
        t: (R*C,) ray parameter (0 where no hit).
        point: (R*C, 3) hit point, rig frame.
        normal: (R*C, 3) outward unit normal, rig frame ((0, 0, 1) for the ground).
        parts: per primitive that won rays, its :class:`PrimitiveHits`.
    """

    hit: np.ndarray
    prim: np.ndarray
    face: np.ndarray
    t: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    parts: list[PrimitiveHits]


def surface_grid(
    buf: HitBuffer,
    origin: np.ndarray,
    dirs: np.ndarray,
    prims: FrozenPrimitives,
    windows: list[list[tuple[slice, slice]]],
) -> SurfaceGrid:
    """Hit points, normals and per-primitive local coordinates of every ray of the grid.

    ``windows[k]`` are the grid windows primitive ``k`` was cast over; its winning rays are found
    there, so the cost is the sum of the windows plus the hits, not primitives × rays.
    """
    width = buf.prim.shape[1]
    prim = buf.prim.reshape(-1)
    face = buf.face.reshape(-1)
    hit = prim != NO_HIT
    t = np.where(hit, buf.t.reshape(-1), np.float32(0.0))
    point = origin.astype(np.float32)[None, :] + t[:, None] * dirs.reshape(-1, 3)
    normal = np.zeros_like(point)
    normal[:, 2] = 1.0
    parts: list[PrimitiveHits] = []
    for k, wins in enumerate(windows):
        for rows, cols in wins:
            r, c = np.nonzero(buf.prim[rows, cols] == k)
            if r.size == 0:
                continue
            at = (r + rows.start) * width + (c + cols.start)
            R = prims.rot[k].astype(np.float32)
            p = point[at]
            loc = (p - prims.center[k].astype(np.float32)) @ R
            f = face[at]
            normal[at] = _local_normal(int(prims.kind[k]), loc, f, prims.size[k]) @ R.T
            parts.append(PrimitiveHits(index=k, at=at, local=loc, face=f, point=p))
    return SurfaceGrid(hit=hit, prim=prim, face=face, t=t, point=point, normal=normal, parts=parts)


def _local_normal(kind: int, loc: np.ndarray, face: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Outward unit normals (n, 3) in the primitive's frame at local hit points ``loc``."""
    n = np.zeros_like(loc)
    if kind == BOX:
        rows = np.arange(loc.shape[0])
        axis = face.astype(np.int64)
        n[rows, axis] = np.sign(loc[rows, axis])
        return n
    if kind == CYLINDER:
        side = face == 0
        n[side, :2] = loc[side, :2] / np.float32(max(size[0], 1e-6))
        n[~side, 2] = np.sign(loc[~side, 2])
        return n
    n = loc / np.maximum(size, 1e-6).astype(np.float32) ** 2
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
