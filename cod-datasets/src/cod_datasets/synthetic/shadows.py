"""Sun shadows and contact shadows on the ground, as bird's-eye rasters looked up per pixel.

Each solid primitive's bounding box is projected onto the ground along the sun direction and
filled as a convex polygon; the rasters are blurred a little for soft edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cod_datasets.synthetic.primitives import Material
from cod_datasets.synthetic.scene import Scene

_NO_SHADOW = (int(Material.PAVEMENT),)


@dataclass(kw_only=True)
class GroundShadows:
    """Rasters over ``x in [x0, x0 + W * res)``, ``y in [y0, y0 + H * res)`` (rig frame)."""

    x0: float
    y0: float
    res: float
    sun: np.ndarray  # (H, W) float32 in [0, 1]: fraction of the sun blocked
    contact: np.ndarray  # (H, W) float32 in [0, 1]: darkening under objects

    def lookup(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = np.floor((x - self.x0) / self.res).astype(np.int64)
        i = np.floor((y - self.y0) / self.res).astype(np.int64)
        h, w = self.sun.shape
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        ii, jj = np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)
        return np.where(inside, self.sun[ii, jj], 0.0), np.where(inside, self.contact[ii, jj], 0.0)


def ground_shadows(
    scene: Scene, ground_z: float, extent: tuple[float, float, float, float], res: float
) -> GroundShadows:
    """Rasterize the shadows of ``scene`` over ``extent = (x_min, x_max, y_min, y_max)``."""
    x_min, x_max, y_min, y_max = extent
    w = int(np.ceil((x_max - x_min) / res))
    h = int(np.ceil((y_max - y_min) / res))
    sun_map = np.zeros((h, w), np.float32)
    contact = np.zeros((h, w), np.float32)
    prims = scene.prims
    L = scene.lighting.sun_dir
    corners = prims.bounding_corners()  # (P, 8, 3)
    lift = (corners[..., 2] - ground_z) / max(L[2], 0.05)
    flat = corners[..., :2] - lift[..., None] * L[None, None, :2]
    strength = np.clip(scene.lighting.sun / 0.9, 0.0, 1.0)
    for k in range(len(prims)):
        if int(prims.material[k]) in _NO_SHADOW:
            continue
        pts = np.round((flat[k] - np.array([x_min, y_min])) / res).astype(np.int32)
        if (
            pts[:, 0].max() < 0
            or pts[:, 1].max() < 0
            or pts[:, 0].min() >= w
            or pts[:, 1].min() >= h
        ):
            continue
        hull = cv2.convexHull(pts.reshape(-1, 1, 2))
        cv2.fillConvexPoly(sun_map, hull, 1.0)
    for obj in scene.objects:
        x, y, _, l, wd, _, yaw = obj.box
        c, s = np.cos(yaw), np.sin(yaw)
        local = (
            np.array([[l / 2, wd / 2], [l / 2, -wd / 2], [-l / 2, -wd / 2], [-l / 2, wd / 2]])
            * 1.05
        )
        poly = local @ np.array([[c, s], [-s, c]]) + np.array([x, y])
        pts = np.round((poly - np.array([x_min, y_min])) / res).astype(np.int32)
        cv2.fillConvexPoly(contact, pts.reshape(-1, 1, 2), 1.0)
    sun_map = cv2.GaussianBlur(sun_map, (0, 0), 0.12 / res) * strength
    contact = cv2.GaussianBlur(contact, (0, 0), 0.35 / res)
    return GroundShadows(x0=x_min, y0=y_min, res=res, sun=sun_map, contact=contact)
