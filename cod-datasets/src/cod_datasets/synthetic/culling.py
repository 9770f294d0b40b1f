"""Which rays can hit a primitive: conservative windows of the LiDAR and camera ray grids.

A window is a pair of slices ``(rows, cols)`` into the ray grid. Bounds are conservative (every
ray that can hit the primitive's bounding box lies inside), so culling never changes a render.
"""

from __future__ import annotations

import numpy as np

from cod_core.geometry import BOX_EDGES, NEAR_PLANE
from cod_datasets.synthetic.rigs import SensorRig

Window = tuple[slice, slice]


def lidar_windows(corners: np.ndarray, rig: SensorRig) -> list[list[Window]]:
    """Windows of the LiDAR grid (beams × azimuth columns) for each primitive.

    Args:
        corners: (P, 8, 3) bounding-box corners in the rig frame.

    Returns:
        P lists of windows (a primitive straddling the ±π azimuth seam gets two).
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
    out: list[list[Window]] = []
    for k in range(len(corners)):
        rows = np.flatnonzero((elev >= el_lo[k] - d_el) & (elev <= el_hi[k] + d_el))
        if rows.size == 0:
            out.append([])
            continue
        row_slice = slice(int(rows[0]), int(rows[-1]) + 1)
        if surrounds[k]:
            out.append([(row_slice, slice(0, len(azim)))])
            continue
        windows = []
        for shift in (-2 * np.pi, 0.0, 2 * np.pi):
            a0 = np.searchsorted(azim, lo[k] + shift - d_az, side="left")
            a1 = np.searchsorted(azim, hi[k] + shift + d_az, side="right")
            if a1 > a0:
                windows.append((row_slice, slice(int(a0), int(a1))))
        out.append(windows)
    return out


def camera_windows(corners: np.ndarray, rig: SensorRig) -> list[Window | None]:
    """Window of the image (rows × columns) each primitive can cover, or None when unseen.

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
    out: list[Window | None] = []
    for k in range(len(corners)):
        if not keep[k].any():
            out.append(None)
            continue
        c0 = min(max(int(np.floor(u0[k])) - 1, 0), w)
        c1 = min(max(int(np.ceil(u1[k])) + 2, 0), w)
        r0 = min(max(int(np.floor(v0[k])) - 1, 0), h)
        r1 = min(max(int(np.ceil(v1[k])) + 2, 0), h)
        out.append((slice(r0, r1), slice(c0, c1)) if c1 > c0 and r1 > r0 else None)
    return out
