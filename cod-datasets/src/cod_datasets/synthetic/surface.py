"""The surfaces the rays of a grid hit: hit points, local points, faces and normals.

Rays are grouped by the primitive they hit — boxes first, then by material, so each material's
rays are contiguous — with one radix sort; every later step then works on runs of rows,
never on primitives × rays. A box's normal is one of its six face normals, so boxes keep a face
code and their normals come from a table. Point arithmetic on (n, 3) arrays goes through
``cv2.transform``, which is several times faster than numpy's small matrix products.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from itertools import pairwise

import cv2
import numpy as np

from cod_datasets.synthetic.primitives import BOX, CYLINDER, FrozenPrimitives
from cod_datasets.synthetic.raycast import HitBuffer, RayGrid


def affine(points: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``points (n, 3) @ M[:, :3].T + M[:, 3]`` in float32 (``M`` (k, 4)), as (n, k)."""
    p = np.ascontiguousarray(points, np.float32).reshape(-1, 1, 3)
    out = cv2.transform(p, np.ascontiguousarray(M, np.float32))
    return out.reshape(len(points), M.shape[0])


def _box_faces(loc: np.ndarray, inv_half: np.ndarray) -> np.ndarray:
    """Face code ``2 · axis + (side > 0)`` of box hit points ``loc (n, 3)`` (``inv_half (n, 3)``
    the inverse half sizes): the axis along which the point is most extreme."""
    qx, qy, qz = (loc[:, i] * inv_half[:, i] for i in range(3))
    ax, ay, az = np.abs(qx), np.abs(qy), np.abs(qz)
    x_wins = ax >= ay
    x_wins &= ax >= az
    y_wins = ay >= az
    y_wins &= ~x_wins
    code = np.where(qz > 0, np.int8(5), np.int8(4))
    code[y_wins] = np.where(qy[y_wins] > 0, np.int8(3), np.int8(2))
    code[x_wins] = np.where(qx[x_wins] > 0, np.int8(1), np.int8(0))
    return code


def _curved_normal(kind: int, loc: np.ndarray, size: np.ndarray, R: np.ndarray):
    """``(cap (n,) bool, normal (n, 3) rig frame)`` of hit points ``loc (n, 3)`` on one
    cylinder or ellipsoid of shape ``size (3,)`` and rotation ``R``."""
    size = np.maximum(size.astype(np.float32), 1e-6)
    if kind == CYLINDER:
        radial = np.hypot(loc[:, 0], loc[:, 1])
        cap = np.abs(loc[:, 2]) / size[2] > radial / size[0]
        n = np.zeros_like(loc)
        n[:, :2] = loc[:, :2] / np.maximum(radial, 1e-6)[:, None]
        n[cap, :2] = 0.0
        n[cap, 2] = np.sign(loc[cap, 2])
    else:  # ellipsoid: the gradient of its equation
        cap = np.zeros(len(loc), bool)
        n = loc / size**2
        n /= np.sqrt(np.maximum(np.einsum("ij,ij->i", n, n), 1e-18))[:, None]
    return cap, affine(n, np.concatenate([R, np.zeros((3, 1))], axis=1))


#: Rows per chunk: the arrays of one step stay in the CPU's cache (about 2x faster than
#: whole-image arrays in numpy).
CHUNK_ROWS = 16384


@dataclass(kw_only=True)
class SurfaceChunk:
    """Surface geometry of ``rows`` (a slice of a :class:`PrimitiveSurfaces`), n rows.

    Attributes:
        at, t, prim: (n,) views of the parent's rows.
        point: (n, 3) hit points, rig frame.
        local: (n, 3) hit points in their primitive's frame.
        face: (n,) int8 — boxes: the axis of the face (0 x, 1 y, 2 z); cylinders: 1 on an end
            cap, 0 on the side; ellipsoids: 0.
        material: the material of every row of the chunk.
    """

    rows: slice
    at: np.ndarray
    t: np.ndarray
    prim: np.ndarray
    point: np.ndarray
    local: np.ndarray
    face: np.ndarray
    material: int
    _code: np.ndarray | None  # boxes: 6 · primitive + face code
    _faces: np.ndarray  # (P * 6, 3) outward face normals of every primitive's box, rig frame
    _normal: np.ndarray | None  # cylinders and ellipsoids: normals, rig frame

    def normal_dot(self, v: np.ndarray) -> np.ndarray:
        """(n,) float32 ``normal @ v`` for a fixed vector ``v (3,)``."""
        v = np.asarray(v, np.float32)
        if self._code is not None:
            return np.take(self._faces @ v, self._code)
        return self._normal @ v

    @property
    def normal(self) -> np.ndarray:
        """(n, 3) outward unit normals, rig frame."""
        if self._code is not None:
            return np.take(self._faces, self._code, axis=0)
        return self._normal


@dataclass(kw_only=True)
class PrimitiveSurfaces:
    """All m rays that hit a primitive, grouped by primitive: boxes first, then cylinders and
    ellipsoids; within that by material, then by primitive.

    Attributes (m rows):
        at: (m,) flat ray indices into the grid.
        t: (m,) ray parameters.
        prim: (m,) the primitive of each row.
        runs: ``(primitive, start, stop)`` of each primitive's rows.
    """

    at: np.ndarray
    t: np.ndarray
    prim: np.ndarray
    runs: list[tuple[int, int, int]]
    grid: RayGrid
    prims: FrozenPrimitives
    _to_local: np.ndarray  # (P, 3, 4) rig → primitive frame
    _inv_half: np.ndarray  # (P, 3) inverse half sizes
    _faces: np.ndarray
    _run_stops: list[int]

    def chunk_slices(self, max_rows: int = CHUNK_ROWS) -> list[slice]:
        """Row slices of at most ``max_rows`` rows, each of one material and one shape family."""
        cuts = {0, len(self.at)}
        key_prev = None
        for k, start, _ in self.runs:
            key = (int(self.prims.kind[k]) != BOX, int(self.prims.material[k]))
            if key != key_prev:
                cuts.add(start)
                key_prev = key
        bounds = sorted(cuts)
        out = []
        for a, b in pairwise(bounds):
            out += [slice(s, min(s + max_rows, b)) for s in range(a, b, max_rows)]
        return out

    def chunk(self, rows: slice) -> SurfaceChunk:
        """The geometry of ``rows`` (one of :meth:`chunk_slices`)."""
        prims, grid = self.prims, self.grid
        at, t, prim = self.at[rows], self.t[rows], self.prim[rows]
        point = np.take(grid.flat_dirs, at, axis=0)
        point *= t[:, None]
        point += grid.origin[None, :]
        local = np.empty_like(point)
        for k, start, stop in self._runs_in(rows):
            piece = slice(start - rows.start, stop - rows.start)
            if stop - start > 64:
                local[piece] = affine(point[piece], self._to_local[k])
            else:
                M = self._to_local[k]
                local[piece] = point[piece] @ M[:, :3].T + M[:, 3]
        first = int(prim[0])
        material = int(prims.material[first])
        if int(prims.kind[first]) == BOX:
            code = _box_faces(local, np.take(self._inv_half, prim, axis=0))
            return SurfaceChunk(
                rows=rows,
                at=at,
                t=t,
                prim=prim,
                point=point,
                local=local,
                face=code // 2,
                material=material,
                _code=prim.astype(np.int64) * 6 + code,
                _faces=self._faces,
                _normal=None,
            )
        face = np.empty(len(at), np.int8)
        normal = np.empty_like(point)
        for k, start, stop in self._runs_in(rows):
            piece = slice(start - rows.start, stop - rows.start)
            cap, normal[piece] = _curved_normal(
                int(prims.kind[k]), local[piece], prims.size[k], prims.rot[k]
            )
            face[piece] = cap
        return SurfaceChunk(
            rows=rows,
            at=at,
            t=t,
            prim=prim,
            point=point,
            local=local,
            face=face,
            material=material,
            _code=None,
            _faces=self._faces,
            _normal=normal,
        )

    def _runs_in(self, rows: slice):
        """``(primitive, start, stop)`` of the runs that overlap ``rows``, clipped to it."""
        first = bisect_right(self._run_stops, rows.start)
        for k, start, stop in self.runs[first:]:
            if start >= rows.stop:
                return
            yield k, max(start, rows.start), min(stop, rows.stop)


def primitive_surfaces(buf: HitBuffer, grid: RayGrid, prims: FrozenPrimitives) -> PrimitiveSurfaces:
    """Group the rays of ``buf`` that hit a primitive (see :class:`PrimitiveSurfaces`)."""
    flat = buf.prim.reshape(-1)
    at = np.flatnonzero(flat >= 0)
    n_prims = len(prims)
    by_kind = np.lexsort((np.arange(n_prims), prims.material, prims.kind != BOX))
    rank = np.empty(n_prims, np.int64)
    rank[by_kind] = np.arange(n_prims)
    keys = np.take(rank, flat[at])
    # A stable sort of small integers is a radix sort in numpy: one pass for 8-bit keys.
    key_type = np.uint8 if n_prims <= 255 else np.int16 if n_prims < 2**15 else np.int64
    order = np.argsort(keys.astype(key_type), kind="stable")
    at = at[order]
    counts = np.bincount(keys, minlength=n_prims)  # per rank
    ends = np.cumsum(counts)
    runs = [
        (int(by_kind[r]), int(ends[r] - counts[r]), int(ends[r])) for r in np.flatnonzero(counts)
    ]
    rot_t = np.transpose(prims.rot, (0, 2, 1))  # row a: local axis a in the rig frame
    shift = -np.einsum("pij,pj->pi", rot_t, prims.center)
    return PrimitiveSurfaces(
        at=at,
        t=buf.t.reshape(-1)[at],
        prim=np.repeat(by_kind, counts),
        runs=runs,
        grid=grid,
        prims=prims,
        _to_local=np.concatenate([rot_t, shift[..., None]], axis=2).astype(np.float32),
        _inv_half=(1.0 / np.maximum(prims.size, 1e-6)).astype(np.float32),
        _faces=np.stack([-rot_t, rot_t], axis=2).reshape(n_prims * 6, 3).astype(np.float32),
        _run_stops=[stop for _, _, stop in runs],
    )
