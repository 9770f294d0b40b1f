"""Sun shadows and contact shadows on the ground, as bird's-eye rasters looked up per pixel.

Each solid primitive's bounding box is projected onto the ground along the sun direction and
filled as a convex polygon (an 8-bit raster, blurred a little for soft edges); each labelled
object darkens the ground under and right around its footprint (a wider blur, computed on a
patch around the object only).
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
    """Rasters over ``x in [x0, x0 + W * res)``, ``y in [y0, y0 + H * res)`` (rig frame), with a
    one-cell border of zeros that every point outside maps to.

    Attributes:
        sun: (H + 2, W + 2) uint8 — share of the sun blocked, × 255 / ``strength``.
        contact: (H + 2, W + 2) float32 in [0, 1] — darkening under objects.
        strength: how much a full shadow blocks (weaker under a hazy sun).
    """

    x0: float
    y0: float
    res: float
    sun: np.ndarray
    contact: np.ndarray
    strength: float

    def cells(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat raster cell (n,) of rig-frame ground points ``(x, y)``; the border if outside."""
        h, w = self.sun.shape
        inv = np.float32(1.0 / self.res)
        j = np.clip((x - np.float32(self.x0)) * inv + 1, 0, w - 1).astype(np.int32)
        i = np.clip((y - np.float32(self.y0)) * inv + 1, 0, h - 1).astype(np.int32)
        i *= w
        i += j
        return i

    def at_cells(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(sun_blocked (n,), contact (n,))`` float32 at flat raster ``cells``."""
        sun = np.take(self.sun.reshape(-1), cells).astype(np.float32)
        sun *= np.float32(self.strength / 255.0)
        return sun, np.take(self.contact.reshape(-1), cells)

    def lookup(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(sun_blocked (n,), contact (n,))`` float32 at rig-frame ground points ``(x, y)``."""
        return self.at_cells(self.cells(x, y))


def _contact(
    scene: Scene, shape: tuple[int, int], x_min: float, y_min: float, res: float
) -> np.ndarray:
    contact = np.zeros(shape, np.float32)
    sigma = 0.35 / res
    pad = int(np.ceil(4 * sigma)) + 1
    for obj in scene.objects:
        x, y, _, l, wd, _, yaw = obj.box
        c, s = np.cos(yaw), np.sin(yaw)
        local = np.array([[l / 2, wd / 2], [l / 2, -wd / 2], [-l / 2, -wd / 2], [-l / 2, wd / 2]])
        poly = (local * 1.05) @ np.array([[c, s], [-s, c]]) + np.array([x, y])
        pts = np.round((poly - np.array([x_min, y_min])) / res).astype(np.int32) + 1
        j0, i0 = pts.min(axis=0) - pad
        j1, i1 = pts.max(axis=0) + pad + 1
        j0, i0 = max(j0, 0), max(i0, 0)
        j1, i1 = min(j1, shape[1]), min(i1, shape[0])
        if j1 <= j0 or i1 <= i0:
            continue
        patch = np.zeros((i1 - i0, j1 - j0), np.float32)
        cv2.fillConvexPoly(patch, (pts - np.array([j0, i0])).reshape(-1, 1, 2), 1.0)
        contact[i0:i1, j0:j1] += cv2.GaussianBlur(patch, (0, 0), sigma)
    return np.minimum(contact, 1.0, out=contact)


def raster_shape(extent: tuple[float, float, float, float], res: float) -> tuple[int, int]:
    """``(H + 2, W + 2)`` of the rasters over ``extent`` (with their border)."""
    x_min, x_max, y_min, y_max = extent
    return int(np.ceil((y_max - y_min) / res)) + 2, int(np.ceil((x_max - x_min) / res)) + 2


def ground_shadows(
    scene: Scene, ground_z: float, extent: tuple[float, float, float, float], res: float
) -> GroundShadows:
    """Rasterize the shadows of ``scene`` over ``extent = (x_min, x_max, y_min, y_max)``."""
    x_min, _, y_min, _ = extent
    h, w = raster_shape(extent, res)
    sun_map = np.zeros((h, w), np.uint8)
    prims = scene.prims
    L = scene.lighting.sun_dir
    corners = prims.bounding_corners()  # (P, 8, 3)
    lift = (corners[..., 2] - ground_z) / max(L[2], 0.05)
    flat = corners[..., :2] - lift[..., None] * L[None, None, :2]
    pts = np.round((flat - np.array([x_min, y_min])) / res).astype(np.int32) + 1
    inside = (
        (pts[..., 0].max(axis=1) >= 0)
        & (pts[..., 1].max(axis=1) >= 0)
        & (pts[..., 0].min(axis=1) < w)
        & (pts[..., 1].min(axis=1) < h)
        & ~np.isin(prims.material, _NO_SHADOW)
    )
    for k in np.flatnonzero(inside):
        cv2.fillConvexPoly(sun_map, cv2.convexHull(pts[k].reshape(-1, 1, 2)), 255)
    sun_map = cv2.GaussianBlur(sun_map, (0, 0), 0.12 / res)
    sun_map[[0, -1], :] = 0
    sun_map[:, [0, -1]] = 0
    contact = _contact(scene, (h, w), x_min, y_min, res)
    contact[[0, -1], :] = 0
    contact[:, [0, -1]] = 0
    strength = float(np.clip(scene.lighting.sun / 0.9, 0.0, 1.0))
    return GroundShadows(
        x0=x_min, y0=y_min, res=res, sun=sun_map, contact=contact, strength=strength
    )
