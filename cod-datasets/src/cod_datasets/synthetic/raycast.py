"""Vectorized ray casting against the generator's primitives (both the LiDAR and the camera use it).

Rays come as a 2-D grid (:class:`RayGrid`: ``dirs (R, C, 3)`` sharing one origin, the sensor, in
the rig frame). A :class:`HitBuffer` holds, per ray, the nearest hit so far: the ray parameter
``t`` (distance along ``dirs``; ``inf`` for no hit) and the primitive index (``NO_HIT``,
``GROUND`` or ≥ 0). The ground plane is intersected in closed form once per grid (it is the same
for every frame of a rig). Primitives are cast one at a time over a rectangular window of the
grid (their culled footprint), so every numpy call works on a view and the cost is the sum of the
windows; boxes aligned with the street (every building, pavement and hedge) share the inverse ray
directions of the frame, so a box costs a few multiplications and comparisons per ray. The many
small windows (people's limbs, poles, far cars) are cast as one flat batch of (ray, primitive)
pairs per shape instead, so their cost is arithmetic, not Python calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from cod_datasets.synthetic.primitives import BOX, CYLINDER, ELLIPSOID, FrozenPrimitives

NO_HIT = -1
GROUND = -2
_EPS = np.float32(1e-3)

Window = tuple[slice, slice]

#: Windows with fewer rays than this are cast together, as one flat batch of (ray, primitive)
#: pairs per shape, instead of one primitive at a time.
BATCH_BELOW = 800
#: Larger windows are cast in bands of about this many rays, so the arrays of one step stay in
#: the CPU's cache (numpy then runs about twice as fast as on whole-image arrays).
BAND_RAYS = 16384


@dataclass(frozen=True, kw_only=True, eq=False)
class RayGrid:
    """Rays ``origin + t · dirs[r, c]`` of one sensor and their ground-plane hits.

    Attributes:
        origin: (3,) float32 sensor position, rig frame.
        dirs: (R, C, 3) float32 ray directions, rig frame.
        ground_z: height of the ground plane ``z = ground_z``.
    """

    origin: np.ndarray
    dirs: np.ndarray
    ground_z: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.dirs.shape[:2]

    @cached_property
    def planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The x, y and z components of ``dirs`` as contiguous (R, C) arrays."""
        return tuple(np.ascontiguousarray(self.dirs[..., i]) for i in range(3))

    @cached_property
    def inv_z(self) -> np.ndarray:
        """(R, C) ``1 / dz`` (±inf for horizontal rays)."""
        with np.errstate(divide="ignore"):
            return (np.float32(1.0) / self.planes[2]).astype(np.float32)

    @cached_property
    def ground_t(self) -> np.ndarray:
        """(R, C) float32 ray parameter of the ground hit, ``inf`` for rays that miss it."""
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (np.float32(self.ground_z - self.origin[2]) * self.inv_z).astype(np.float32)
        return np.where((self.planes[2] < 0) & (t > _EPS), t, np.float32(np.inf))

    @cached_property
    def flat_dirs(self) -> np.ndarray:
        """(R*C, 3) float32 view of ``dirs``."""
        return self.dirs.reshape(-1, 3)


def ray_grid(origin: np.ndarray, dirs: np.ndarray, ground_z: float) -> RayGrid:
    return RayGrid(
        origin=np.asarray(origin, np.float32),
        dirs=np.ascontiguousarray(dirs, np.float32),
        ground_z=float(ground_z),
    )


@dataclass(kw_only=True)
class HitBuffer:
    """Nearest hits of a ray grid: ``t (R, C) float32`` and ``prim (R, C) int32``."""

    t: np.ndarray
    prim: np.ndarray

    @classmethod
    def with_ground(cls, grid: RayGrid) -> HitBuffer:
        """A buffer holding the ground hits of ``grid`` (everything else: no hit)."""
        t = grid.ground_t.copy()
        prim = np.where(np.isfinite(t), np.int32(GROUND), np.int32(NO_HIT)).astype(np.int32)
        return cls(t=t, prim=prim)


class StreetAxes:
    """The inverse ray directions of a grid in the street's axes (rotation ``rot`` about z),
    computed once per frame and shared by every box with that rotation."""

    def __init__(self, grid: RayGrid, rot: np.ndarray) -> None:
        self.rot = np.asarray(rot, np.float64)
        c, s = np.float32(self.rot[0, 0]), np.float32(self.rot[1, 0])
        dx, dy, _ = grid.planes
        with np.errstate(divide="ignore"):
            self.inv_x = np.float32(1.0) / (c * dx + s * dy)
            self.inv_y = np.float32(1.0) / (c * dy - s * dx)

    def matches(self, rot: np.ndarray) -> bool:
        return bool(np.array_equal(rot, self.rot))


def _slab(lo, hi, inv, tn, tf, first: bool) -> None:
    """Intersect the ray parameters with one slab ``lo <= o + t d <= hi`` (``inv = 1 / d``)."""
    t1 = lo * inv
    t2 = hi * inv
    if first:
        np.minimum(t1, t2, out=tn)
        np.maximum(t1, t2, out=tf)
        return
    np.maximum(tn, np.minimum(t1, t2), out=tn)
    np.minimum(tf, np.maximum(t1, t2), out=tf)


def _box(o: np.ndarray, inv: tuple[np.ndarray, ...], half: np.ndarray) -> np.ndarray:
    """Entry parameter of the rays (local origin ``o``, inverse local directions) into the box."""
    shape = inv[0].shape
    tn = np.empty(shape, np.float32)
    tf = np.empty(shape, np.float32)
    with np.errstate(invalid="ignore"):
        for axis in range(3):
            lo = np.float32(-half[axis] - o[axis])
            hi = np.float32(half[axis] - o[axis])
            _slab(lo, hi, inv[axis], tn, tf, axis == 0)
        ok = tf >= tn  # False where NaN (a ray in a slab's plane)
        ok &= tn > _EPS
    np.copyto(tn, np.float32(np.inf), where=~ok)
    return tn


def _cylinder(o: np.ndarray, dx, dy, dz, inv_z, size: np.ndarray) -> np.ndarray:
    r, r_in, hz = (float(v) for v in size)
    a = dx * dx + dy * dy
    b = np.float32(o[0]) * dx + np.float32(o[1]) * dy
    c = np.float32(o[0] ** 2 + o[1] ** 2 - r * r)
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        side_ok = (disc >= 0) & (t_side > _EPS) & (np.abs(np.float32(o[2]) + t_side * dz) <= hz)
        t_cap = (-np.sign(dz) * np.float32(hz) - np.float32(o[2])) * inv_z
        x = np.float32(o[0]) + t_cap * dx
        y = np.float32(o[1]) + t_cap * dy
        rr = x * x + y * y
        cap_ok = (t_cap > _EPS) & (rr <= r * r) & (rr >= r_in * r_in)
    t = np.where(side_ok, t_side, np.float32(np.inf))
    np.copyto(t, t_cap, where=cap_ok & (t_cap < t))
    return t


def _ellipsoid(o: np.ndarray, dx, dy, dz, size: np.ndarray) -> np.ndarray:
    ox, oy, oz = (np.float32(v) for v in o / size)
    ux, uy, uz = dx / np.float32(size[0]), dy / np.float32(size[1]), dz / np.float32(size[2])
    a = ux * ux + uy * uy + uz * uz
    b = ox * ux + oy * uy + oz * uz
    c = np.float32(ox * ox + oy * oy + oz * oz - 1.0)
    disc = b * b - a * c
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    t[(disc < 0) | (t <= _EPS)] = np.inf
    return t


def primitive_t(
    grid: RayGrid,
    prims: FrozenPrimitives,
    index: int,
    window: Window,
    street: StreetAxes | None = None,
) -> np.ndarray:
    """(h, w) float32 entry parameter of the rays of ``window`` into primitive ``index`` (inf: miss)."""
    rows, cols = window
    R = prims.rot[index]
    o = R.T @ (grid.origin.astype(np.float64) - prims.center[index])
    kind = int(prims.kind[index])
    size = prims.size[index]
    if kind == BOX and street is not None and street.matches(R):
        inv = (street.inv_x[rows, cols], street.inv_y[rows, cols], grid.inv_z[rows, cols])
        return _box(o, inv, size)
    dx, dy, dz = (p[rows, cols] for p in grid.planes)
    upright = R[2, 2] == 1.0  # rotation about z only: local z is the rig's z
    if upright:
        c, s = np.float32(R[0, 0]), np.float32(R[1, 0])
        lx, ly, lz = c * dx + s * dy, c * dy - s * dx, dz
    else:
        Rf = R.astype(np.float32)
        lx, ly, lz = (dx * Rf[0, i] + dy * Rf[1, i] + dz * Rf[2, i] for i in range(3))
    with np.errstate(divide="ignore"):
        inv_z = grid.inv_z[rows, cols] if upright else np.float32(1.0) / lz
        if kind == BOX:
            return _box(o, (np.float32(1.0) / lx, np.float32(1.0) / ly, inv_z), size)
    if kind == CYLINDER:
        return _cylinder(o, lx, ly, lz, inv_z, size)
    return _ellipsoid(o, lx, ly, lz, size)


def keep_nearer(buf: HitBuffer, t: np.ndarray, index: int, window: Window) -> None:
    """Make primitive ``index`` the hit of the rays of ``window`` where it is nearer."""
    t_view = buf.t[window]
    better = t < t_view
    np.copyto(t_view, t, where=better)
    np.copyto(buf.prim[window], np.int32(index), where=better)


@dataclass(kw_only=True)
class HitPairs:
    """Rays ``ray (n,)`` (flat indices) on which primitive ``prim (n,)`` lies, nearest or not."""

    ray: np.ndarray
    prim: np.ndarray


def _pairs(windows, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat ray indices of every window and the window each belongs to."""
    w = windows.c1 - windows.c0
    sizes = (windows.r1 - windows.r0) * w
    item = np.repeat(np.arange(len(windows)), sizes)
    q = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    ww = w[item]
    ray = (windows.r0[item] + q // ww) * width + windows.c0[item] + q % ww
    return ray, item


def _batch_t(
    grid: RayGrid, kind: int, rot: np.ndarray, o: np.ndarray, size: np.ndarray, ray: np.ndarray
) -> np.ndarray:
    """Entry parameters (n,) of rays ``ray`` into primitives of one ``kind``, given per pair
    as ``rot (3, 3, n)`` (local → rig), local ray origins ``o (3, n)`` and ``size (3, n)``."""
    d = [np.take(p.reshape(-1), ray) for p in grid.planes]
    lx, ly, lz = (d[0] * rot[0, i] + d[1] * rot[1, i] + d[2] * rot[2, i] for i in range(3))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == BOX:
            tn = np.full(len(ray), -np.inf, np.float32)
            tf = np.full(len(ray), np.inf, np.float32)
            for axis, dl in enumerate((lx, ly, lz)):
                inv = np.float32(1.0) / dl
                t1 = (-size[axis] - o[axis]) * inv
                t2 = (size[axis] - o[axis]) * inv
                np.maximum(tn, np.minimum(t1, t2), out=tn)
                np.minimum(tf, np.maximum(t1, t2), out=tf)
            ok = (tf >= tn) & (tn > _EPS)
            return np.where(ok, tn, np.float32(np.inf))
        if kind == ELLIPSOID:
            ux, uy, uz = lx / size[0], ly / size[1], lz / size[2]
            ox, oy, oz = o[0] / size[0], o[1] / size[1], o[2] / size[2]
            a = ux * ux + uy * uy + uz * uz
            b = ox * ux + oy * uy + oz * uz
            c = ox * ox + oy * oy + oz * oz - 1.0
            disc = b * b - a * c
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
            return np.where((disc >= 0) & (t > _EPS), t, np.float32(np.inf))
        r, r_in, hz = size
        a = lx * lx + ly * ly
        b = o[0] * lx + o[1] * ly
        c = o[0] ** 2 + o[1] ** 2 - r * r
        disc = b * b - a * c
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        side_ok = (disc >= 0) & (t_side > _EPS) & (np.abs(o[2] + t_side * lz) <= hz)
        t_cap = (-np.sign(lz) * hz - o[2]) / lz
        x = o[0] + t_cap * lx
        y = o[1] + t_cap * ly
        rr = x * x + y * y
        cap_ok = (t_cap > _EPS) & (rr <= r * r) & (rr >= r_in * r_in)
    t = np.where(side_ok, t_side, np.float32(np.inf))
    np.copyto(t, t_cap, where=cap_ok & (t_cap < t))
    return t


def _cast_batch(buf: HitBuffer, grid: RayGrid, prims: FrozenPrimitives, windows) -> HitPairs:
    """Cast all ``windows`` as flat (ray, primitive) pairs; returns the pairs that hit."""
    ray, item = _pairs(windows, buf.t.shape[1])
    k_w = windows.prim
    rot_w = prims.rot[k_w]  # (m, 3, 3), per window
    o_w = np.einsum("mji,mj->mi", rot_w, grid.origin.astype(np.float64) - prims.center[k_w])
    kind_w = prims.kind[k_w]
    t = np.empty(len(ray), np.float32)
    kinds = kind_w[item]
    for kind in np.unique(kind_w):
        sel = np.flatnonzero(kinds == kind)
        it = item[sel]
        rot = rot_w.astype(np.float32).transpose(1, 2, 0)[:, :, it]  # (3, 3, n)
        o = o_w.astype(np.float32).T[:, it]
        size = prims.size[k_w].astype(np.float32).T[:, it]
        t[sel] = _batch_t(grid, int(kind), rot, o, size, ray[sel])
    hit = np.flatnonzero(t < np.inf)
    ray, k, t = ray[hit], k_w[item[hit]], t[hit]
    t_flat, prim_flat = buf.t.reshape(-1), buf.prim.reshape(-1)
    np.minimum.at(t_flat, ray, t)
    won = np.flatnonzero(t_flat[ray] == t)
    # Exact ties between two primitives go to the higher index (ufunc.at: order-independent).
    prim_flat[ray[won]] = np.int32(-(2**31))
    np.maximum.at(prim_flat, ray[won], k[won].astype(np.int32))
    return HitPairs(ray=ray, prim=k)


def cast_windows(
    buf: HitBuffer,
    grid: RayGrid,
    prims: FrozenPrimitives,
    windows,
    street: StreetAxes | None,
    *,
    collect: np.ndarray | None = None,
) -> HitPairs:
    """Cast every primitive over its windows (a ``culling.Windows``) into ``buf``.

    Args:
        collect: (P,) bool — primitives whose rays are wanted back (hit at all, nearest or not).

    Returns:
        The (ray, primitive) pairs of the ``collect`` primitives.
    """
    small = windows.area < BATCH_BELOW
    width = buf.t.shape[1]
    rays, owners = [], []
    for i in np.flatnonzero(~small):
        k = int(windows.prim[i])
        rows, cols = windows.window(i)
        step = max(BAND_RAYS // (cols.stop - cols.start), 1)
        for r0 in range(rows.start, rows.stop, step):
            win = (slice(r0, min(r0 + step, rows.stop)), cols)
            t = primitive_t(grid, prims, k, win, street)
            keep_nearer(buf, t, k, win)
            if collect is not None and collect[k]:
                r, c = np.nonzero(t < np.inf)
                rays.append((r + win[0].start) * width + c + win[1].start)
                owners.append(np.full(len(r), k, np.int64))
    if small.any():
        pairs = _cast_batch(buf, grid, prims, windows.select(small))
        if collect is not None:
            wanted = collect[pairs.prim]
            rays.append(pairs.ray[wanted])
            owners.append(pairs.prim[wanted])
    if not rays:
        return HitPairs(ray=np.zeros(0, np.int64), prim=np.zeros(0, np.int64))
    return HitPairs(ray=np.concatenate(rays), prim=np.concatenate(owners))
