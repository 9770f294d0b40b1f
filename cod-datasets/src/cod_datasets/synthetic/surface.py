"""The surfaces the rays of a grid hit: per primitive, its rays, hit points, faces and normals.

Rays are grouped by the primitive they hit with one radix sort, so every later step works on
each primitive's own rays (views into one array), never on primitives × rays. A box's normal is
one of its six face normals, so boxes keep a face code and their normals come from a table.
Point arithmetic on (n, 3) arrays goes through ``cv2.transform``, which is several times faster
than numpy's small matrix products.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cod_datasets.synthetic.primitives import BOX, CYLINDER, FrozenPrimitives
from cod_datasets.synthetic.raycast import HitBuffer, RayGrid


def affine(points: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``points (n, 3) @ M[:, :3].T + M[:, 3]`` in float32 (``M`` (k, 4)), as (n, k)."""
    p = np.ascontiguousarray(points, np.float32).reshape(-1, 1, 3)
    out = cv2.transform(p, np.ascontiguousarray(M, np.float32))
    return out.reshape(len(points), M.shape[0])


def dot(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) float32 ``points (n, 3) @ v (3,)``."""
    return affine(points, np.append(np.asarray(v, np.float32), 0.0)[None])[:, 0]


def _box_faces(loc: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Face code ``2 · axis + (side > 0)`` of box hit points ``loc`` (the most extreme axis)."""
    scale = np.zeros((3, 4), np.float32)
    scale[[0, 1, 2], [0, 1, 2]] = 1.0 / np.maximum(half, 1e-6)
    qx, qy, qz = (q.reshape(-1) for q in cv2.split(affine(loc, scale).reshape(-1, 1, 3)))
    ax, ay, az = np.abs(qx), np.abs(qy), np.abs(qz)
    x_wins = ax >= ay
    x_wins &= ax >= az
    y_wins = ay >= az
    y_wins &= ~x_wins
    code = np.where(qz > 0, np.int8(5), np.int8(4))
    code[y_wins] = np.where(qy[y_wins] > 0, np.int8(3), np.int8(2))
    code[x_wins] = np.where(qx[x_wins] > 0, np.int8(1), np.int8(0))
    return code


def _box_faces_rows(loc: np.ndarray, half: np.ndarray) -> np.ndarray:
    """:func:`_box_faces` with one half-size ``half (n, 3)`` per row."""
    q = loc / np.maximum(half, 1e-6)
    a = np.abs(q)
    x_wins = (a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2])
    y_wins = ~x_wins & (a[:, 1] >= a[:, 2])
    axis = np.where(x_wins, 0, np.where(y_wins, 1, 2))
    side = q[np.arange(len(q)), axis] > 0
    return (axis * 2 + side).astype(np.int8)


def _curved_normals(kind: int, loc: np.ndarray, size: np.ndarray, R: np.ndarray):
    """``(face (n,), normal (n, 3))`` of cylinder or ellipsoid hit points ``loc``."""
    if kind == CYLINDER:
        r, _, hz = (max(float(v), 1e-6) for v in size)
        radial = np.hypot(loc[:, 0], loc[:, 1])
        cap = np.abs(loc[:, 2]) / np.float32(hz) > radial / np.float32(r)
        n = np.zeros_like(loc)
        n[:, :2] = loc[:, :2] / np.maximum(radial, 1e-6)[:, None]
        n[cap, :2] = 0.0
        n[cap, 2] = np.sign(loc[cap, 2])
        face = cap.astype(np.int8)
    else:
        n = loc / (np.maximum(size, 1e-6).astype(np.float32) ** 2)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        face = np.zeros(len(loc), np.int8)
    return face, affine(n, np.concatenate([R, np.zeros((3, 1))], axis=1))


class SurfacePart:
    """The rays primitive ``index`` won: rows ``rows`` of a :class:`PrimitiveSurfaces`.

    Attributes (n rays): ``at``, ``t``, ``point`` (views), ``local (n, 3)`` hit points in the
    primitive's frame, ``face (n,)`` int8 — boxes: the axis of the face (0 x, 1 y, 2 z);
    cylinders: 1 on an end cap, 0 on the side; ellipsoids: 0.
    """

    def __init__(self, owner: PrimitiveSurfaces, index: int, rows: slice, prims) -> None:
        self.index, self.rows = index, rows
        self.at, self.t, self.point = owner.at[rows], owner.t[rows], owner.point[rows]
        self.local = affine(self.point, owner.to_local[index])
        self.kind = int(prims.kind[index])
        if self.kind == BOX:
            self.code = _box_faces(self.local, prims.size[index])
            self.face = self.code // 2
            self._faces = owner.face_normals[index]  # (6, 3) outward normals, rig frame
            self._normal = None
        else:
            R = prims.rot[index]
            self.face, self._normal = _curved_normals(self.kind, self.local, prims.size[index], R)

    @property
    def normal(self) -> np.ndarray:
        """(n, 3) outward unit normals, rig frame."""
        if self._normal is None:
            return self._faces[self.code]
        return self._normal

    def normal_dot(self, v: np.ndarray) -> np.ndarray:
        """(n,) float32 ``normal @ v`` for a fixed vector ``v (3,)``."""
        if self._normal is None:
            return np.take(self._faces @ np.asarray(v, np.float32), self.code)
        return dot(self._normal, v)


@dataclass(kw_only=True)
class PrimitiveSurfaces:
    """All m rays that hit a primitive, grouped by primitive: ``at (m,)`` flat ray indices,
    ``t (m,)``, ``point (m, 3)`` (rig frame); ``parts`` one :class:`SurfacePart` per primitive;
    per primitive, ``to_local (P, 3, 4)`` the rig → primitive affine map and ``face_normals
    (P, 6, 3)`` the outward normals of its bounding box's faces (-x, +x, -y, +y, -z, +z)."""

    at: np.ndarray
    t: np.ndarray
    point: np.ndarray
    parts: list[SurfacePart]
    to_local: np.ndarray
    face_normals: np.ndarray
    prim: np.ndarray

    def normals(self, prims: FrozenPrimitives) -> tuple[np.ndarray, np.ndarray]:
        """``(normal (m, 3), face (m,))`` of every row at once (no per-primitive work: for
        callers that need the geometry but not the primitives' own pixels)."""
        M = self.to_local[self.prim]  # (m, 3, 4)
        loc = np.einsum("mij,mj->mi", M[:, :, :3], self.point) + M[:, :, 3]
        kind = prims.kind[self.prim]
        size = prims.size[self.prim].astype(np.float32)
        normal = np.empty_like(loc)
        face = np.zeros(len(loc), np.int8)
        box = np.flatnonzero(kind == BOX)
        code = _box_faces_rows(loc[box], size[box])
        normal[box] = self.face_normals[self.prim[box], code]
        face[box] = code // 2
        curved = np.flatnonzero(kind != BOX)
        if curved.size:
            cyl = kind[curved] == CYLINDER
            lc, sc = loc[curved], size[curved]
            radial = np.hypot(lc[:, 0], lc[:, 1])
            cap = cyl & (np.abs(lc[:, 2]) / np.maximum(sc[:, 2], 1e-6) > radial / sc[:, 0])
            n = lc / np.maximum(sc, 1e-6) ** 2  # ellipsoid
            n[cyl, :2] = lc[cyl, :2] / np.maximum(radial[cyl], 1e-6)[:, None]
            n[cyl, 2] = 0.0
            n[cap, :2] = 0.0
            n[cap, 2] = np.sign(lc[cap, 2])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
            R = self.to_local[self.prim[curved], :, :3]  # rig → local; normals go back
            normal[curved] = np.einsum("mji,mj->mi", R, n)
            face[curved] = cap
        return normal, face


def primitive_surfaces(
    buf: HitBuffer, grid: RayGrid, prims: FrozenPrimitives, *, parts: bool = True
) -> PrimitiveSurfaces:
    """Group the rays of ``buf`` that hit a primitive; with ``parts``, one :class:`SurfacePart`
    per primitive (local points, faces, normals) for per-primitive shading."""
    flat = buf.prim.reshape(-1)
    at = np.flatnonzero(flat >= 0)
    keys = flat[at]
    small = len(prims) < np.iinfo(np.int16).max
    order = np.argsort(keys.astype(np.int16) if small else keys, kind="stable")  # radix sort
    at = at[order]
    counts = np.bincount(keys, minlength=len(prims))
    ends = np.cumsum(counts)
    t = buf.t.reshape(-1)[at]
    point = np.take(grid.flat_dirs, at, axis=0)
    point *= t[:, None]
    point += grid.origin[None, :]
    rot_t = np.transpose(prims.rot, (0, 2, 1))
    to_local = np.concatenate([rot_t, -np.einsum("pij,pj->pi", rot_t, prims.center)[..., None]], 2)
    axes = np.transpose(prims.rot, (0, 2, 1))  # (P, 3, 3): row a is local axis a in the rig frame
    face_normals = np.stack([-axes, axes], axis=2).reshape(len(prims), 6, 3)
    out = PrimitiveSurfaces(
        at=at,
        t=t,
        point=point,
        parts=[],
        to_local=to_local.astype(np.float32),
        face_normals=face_normals.astype(np.float32),
        prim=np.sort(keys),
    )
    if not parts:
        return out
    for k in np.flatnonzero(counts):
        rows = slice(int(ends[k] - counts[k]), int(ends[k]))
        out.parts.append(SurfacePart(out, int(k), rows, prims))
    return out
