"""The ray caster's two paths (one window at a time, and small windows as one batch) against
each other and against closed-form hits."""

from __future__ import annotations

import numpy as np

from cod_datasets.synthetic.culling import Windows
from cod_datasets.synthetic.primitives import (
    BOX,
    CYLINDER,
    ELLIPSOID,
    Material,
    PrimitiveSet,
    rotation_x,
    rotation_z,
)
from cod_datasets.synthetic.raycast import (
    NO_HIT,
    HitBuffer,
    StreetAxes,
    _cast_batch,
    primitive_t,
    ray_grid,
)


def _grid(rows: int = 40, cols: int = 60):
    """A small pinhole grid looking along +x from (0, 0, 1.5)."""
    v, u = np.meshgrid(np.linspace(-0.4, 0.2, rows), np.linspace(-0.5, 0.5, cols), indexing="ij")
    dirs = np.stack([np.ones_like(u), -u, -v], axis=-1)
    return ray_grid(np.array([0.0, 0.0, 1.5]), dirs, ground_z=0.0)


def _prims():
    prims = PrimitiveSet()
    common = dict(material=Material.WALL, color=(0.5, 0.5, 0.5), reflectivity=0.3)
    prims.add(kind=BOX, center=(8.0, 0.5, 1.0), rot=rotation_z(0.3), size=(1.0, 0.6, 0.8), **common)
    tilted = rotation_z(-0.4) @ rotation_x(0.5)
    prims.add(kind=CYLINDER, center=(6.0, -1.0, 1.2), rot=tilted, size=(0.4, 0.1, 0.5), **common)
    prims.add(
        kind=ELLIPSOID, center=(7.0, 1.5, 1.6), rot=rotation_z(1.0), size=(0.5, 0.3, 0.4), **common
    )
    prims.add(
        kind=BOX, center=(9.0, -2.0, 0.8), rot=rotation_z(0.0), size=(0.5, 0.5, 0.8), **common
    )
    return prims.freeze()


def test_batched_and_windowed_casting_agree():
    grid, prims = _grid(), _prims()
    street = StreetAxes(grid, rotation_z(0.0))  # the last box is street-aligned
    rows, cols = grid.shape
    for k in range(len(prims)):
        one = primitive_t(grid, prims, k, (slice(0, rows), slice(0, cols)), street)
        buf = HitBuffer(
            t=np.full(grid.shape, np.inf, np.float32), prim=np.full(grid.shape, NO_HIT, np.int32)
        )
        table = Windows(
            prim=np.array([k]),
            r0=np.array([0]),
            r1=np.array([rows]),
            c0=np.array([0]),
            c1=np.array([cols]),
        )
        _cast_batch(buf, grid, prims, table)
        hit_one, hit_batch = np.isfinite(one), np.isfinite(buf.t)
        assert hit_one.sum() > 20, k
        assert (hit_one != hit_batch).mean() < 0.002, k  # grazing rays may differ
        both = hit_one & hit_batch
        np.testing.assert_allclose(buf.t[both], one[both], rtol=1e-4, err_msg=str(k))
        assert (buf.prim[hit_batch] == k).all()


def test_hits_match_closed_form():
    grid, prims = _grid(), _prims()
    rows, cols = grid.shape
    # A ray straight at the axis-aligned box's centre enters its near face x = 9 - 0.5.
    d = np.array([8.5, -2.0, 0.8 - 1.5])
    d = d / d[0]
    mini = ray_grid(grid.origin, d[None, None, :].astype(np.float32), ground_z=0.0)
    t = primitive_t(mini, prims, 3, (slice(0, 1), slice(0, 1)), None)
    assert abs(float(t[0, 0]) - 8.5) < 1e-4
    # Every hit point lies on the primitive's surface.
    for k in range(3):
        t = primitive_t(grid, prims, k, (slice(0, rows), slice(0, cols)), None)
        hit = np.isfinite(t)
        p = grid.origin + t[hit][:, None] * grid.dirs[hit]
        loc = (p - prims.center[k]) @ prims.rot[k]
        a, b, c = prims.size[k]
        if prims.kind[k] == BOX:
            np.testing.assert_allclose(np.abs(loc / [a, b, c]).max(axis=1), 1.0, atol=2e-3)
        elif prims.kind[k] == ELLIPSOID:
            np.testing.assert_allclose(((loc / [a, b, c]) ** 2).sum(axis=1), 1.0, atol=2e-3)
        else:  # cylinder: on the side or on a cap
            side = np.abs(np.hypot(loc[:, 0], loc[:, 1]) - a) < 2e-3
            cap = np.abs(np.abs(loc[:, 2]) - c) < 2e-3
            assert (side | cap).all()
