"""Which rays can hit a primitive: conservative windows of the LiDAR and camera ray grids.

A window is a rectangle ``rows r0:r1 × cols c0:c1`` of a ray grid. Bounds are conservative
(every ray that can hit the primitive's bounding box lies inside), so culling never changes a
render. Both functions work on all primitives at once and return a :class:`Windows` table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cod_core.geometry import BOX_EDGES, NEAR_PLANE
from cod_datasets.synthetic.rigs import SensorRig

Window = tuple[slice, slice]


@dataclass(frozen=True, kw_only=True)
class Windows:
    """``n`` windows: ``prim (n,)`` the primitive each belongs to (ascending), and their bounds
    ``r0, r1, c0, c1 (n,)`` (half-open, non-empty). A primitive may have several (the LiDAR's
    azimuth seam) or none (culled)."""

    prim: np.ndarray
    r0: np.ndarray
    r1: np.ndarray
    c0: np.ndarray
    c1: np.ndarray

    def __len__(self) -> int:
        return int(self.prim.shape[0])

    @property
    def area(self) -> np.ndarray:
        return (self.r1 - self.r0) * (self.c1 - self.c0)

    def window(self, i: int) -> Window:
        """Window ``i`` as a pair of slices."""
        return (
            slice(int(self.r0[i]), int(self.r1[i])),
            slice(int(self.c0[i]), int(self.c1[i])),
        )

    def select(self, mask: np.ndarray) -> Windows:
        return Windows(
            prim=self.prim[mask],
            r0=self.r0[mask],
            r1=self.r1[mask],
            c0=self.c0[mask],
            c1=self.c1[mask],
        )


def _table(prim, r0, r1, c0, c1) -> Windows:
    prim, r0, r1, c0, c1 = (np.asarray(a, np.int64).reshape(-1) for a in (prim, r0, r1, c0, c1))
    keep = (r1 > r0) & (c1 > c0)
    order = np.argsort(prim[keep], kind="stable")
    return Windows(
        prim=prim[keep][order],
        r0=r0[keep][order],
        r1=r1[keep][order],
        c0=c0[keep][order],
        c1=c1[keep][order],
    )


def lidar_windows(corners: np.ndarray, rig: SensorRig) -> Windows:
    """Windows of the LiDAR grid (beams × azimuth columns) of every primitive.

    Args:
        corners: (P, 8, 3) bounding-box corners in the rig frame.
    """
    rel = corners - rig.lidar_origin[None, None, :]
    centre = rel.mean(axis=1)
    r_centre = np.hypot(centre[:, 0], centre[:, 1])
    radius = np.max(
        np.hypot(rel[..., 0] - centre[:, None, 0], rel[..., 1] - centre[:, None, 1]), axis=1
    )
    az_c = np.arctan2(centre[:, 1], centre[:, 0])
    az = np.arctan2(rel[..., 1], rel[..., 0])
    dev = np.angle(np.exp(1j * (az - az_c[:, None])))
    lo, hi = az_c + dev.min(axis=1), az_c + dev.max(axis=1)
    surrounds = r_centre <= radius + 0.05
    r_min = np.maximum(r_centre - radius, 0.05)
    r_max = r_centre + radius
    z_min, z_max = rel[..., 2].min(axis=1), rel[..., 2].max(axis=1)
    el_hi = np.arctan2(z_max, np.where(z_max > 0, r_min, r_max))
    el_lo = np.arctan2(z_min, np.where(z_min < 0, r_min, r_max))
    elev, azim = rig.elevations, rig.azimuths
    d_el = np.abs(np.diff(elev)).max() if len(elev) > 1 else 0.01
    d_az = np.abs(np.diff(azim)).max() if len(azim) > 1 else 0.01
    # Beams are sorted by descending elevation: the rows are one contiguous run.
    neg = -elev
    r0 = np.searchsorted(neg, -(el_hi + d_el), side="left")
    r1 = np.searchsorted(neg, -(el_lo - d_el), side="right")
    k = np.arange(len(corners))
    prims, rows0, rows1, cols0, cols1 = [k[surrounds]], [r0[surrounds]], [r1[surrounds]], [], []
    cols0.append(np.zeros(int(surrounds.sum()), np.int64))
    cols1.append(np.full(int(surrounds.sum()), len(azim), np.int64))
    part = ~surrounds
    for shift in (-2 * np.pi, 0.0, 2 * np.pi):
        prims.append(k[part])
        rows0.append(r0[part])
        rows1.append(r1[part])
        cols0.append(np.searchsorted(azim, lo[part] + shift - d_az, side="left"))
        cols1.append(np.searchsorted(azim, hi[part] + shift + d_az, side="right"))
    return _table(*(np.concatenate(a) for a in (prims, rows0, rows1, cols0, cols1)))


def camera_windows(corners: np.ndarray, rig: SensorRig) -> Windows:
    """Window of the image (rows × columns) each primitive can cover (at most one each).

    The bounding box is cut by the near plane before projection, so boxes reaching behind the
    camera are bounded correctly.
    """
    T = rig.calib.velo_to_rect
    rect = corners @ T[:3, :3].T + T[:3, 3]  # (P, 8, 3)
    start, end = rect[:, BOX_EDGES[:, 0]], rect[:, BOX_EDGES[:, 1]]
    z0, z1 = start[..., 2], end[..., 2]
    crosses = (z0 - NEAR_PLANE) * (z1 - NEAR_PLANE) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (NEAR_PLANE - z0) / (z1 - z0), 0.0)
    cut = start + t[..., None] * (end - start)
    points = np.concatenate([rect, cut], axis=1)
    keep = np.concatenate([rect[..., 2] >= NEAR_PLANE, crosses], axis=1)
    P = rig.calib.P2
    hom = points @ P[:, :3].T + P[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = hom[..., :2] / hom[..., 2:3]
    big = 1e9
    u0 = np.where(keep, uv[..., 0], big).min(axis=1)
    v0 = np.where(keep, uv[..., 1], big).min(axis=1)
    u1 = np.where(keep, uv[..., 0], -big).max(axis=1)
    v1 = np.where(keep, uv[..., 1], -big).max(axis=1)
    h, w = rig.image_size
    seen = keep.any(axis=1)
    c0 = np.clip(np.floor(np.clip(u0, -big, big)) - 1, 0, w)
    c1 = np.clip(np.ceil(np.clip(u1, -big, big)) + 2, 0, w)
    r0 = np.clip(np.floor(np.clip(v0, -big, big)) - 1, 0, h)
    r1 = np.clip(np.ceil(np.clip(v1, -big, big)) + 2, 0, h)
    k = np.flatnonzero(seen)
    return _table(k, r0[k], r1[k], c0[k], c1[k])
