"""A spinning multi-beam LiDAR: every beam × azimuth ray cast against the scene at once.

Returns points ``(x, y, z, intensity)`` in the rig frame with range noise, dropout (more on glass,
dark and grazing surfaces and far away) and an intensity from the surface's reflectivity and the
angle of incidence, quantized to 0.01 as in KITTI's velodyne files.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from cod_datasets.synthetic.culling import lidar_windows
from cod_datasets.synthetic.primitives import Material
from cod_datasets.synthetic.raycast import GROUND, HitBuffer, StreetAxes, cast_windows
from cod_datasets.synthetic.rigs import SensorRig
from cod_datasets.synthetic.scene import Scene
from cod_datasets.synthetic.surface import primitive_surfaces

#: LiDAR reflectivity of ground materials.
GROUND_REFLECTIVITY = {
    int(Material.ASPHALT): 0.2,
    int(Material.MARKING): 0.62,
    int(Material.PAVEMENT): 0.3,
    int(Material.GRASS): 0.42,
}

RANGE_NOISE = 0.012


@lru_cache(maxsize=1)
def _normal_quantiles() -> np.ndarray:
    """(65536,) float32 quantiles of the standard normal distribution at (i + 0.5) / 65536:
    P. J. Acklam's rational approximation (relative error below 1.2e-9)."""
    p = (np.arange(65536) + 0.5) / 65536
    a = [
        -39.69683028665376,
        220.9460984245205,
        -275.9285104469687,
        138.3577518672690,
        -30.66479806614716,
        2.506628277459239,
    ]
    b = [
        -54.47609879822406,
        161.5858368580409,
        -155.6989798598866,
        66.80131188771972,
        -13.28068155288572,
    ]
    c = [
        -0.007784894002430293,
        -0.3223964580411365,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ]
    d = [0.007784695709041462, 0.3224671290700398, 2.445134137142996, 3.754408661907416]
    q = np.sqrt(-2 * np.log(np.minimum(p, 1 - p)))
    tail = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
        (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1
    )
    r = (p - 0.5) ** 2
    mid = (
        (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5])
        * (p - 0.5)
        / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1)
    )
    z = np.where(np.abs(p - 0.5) <= 0.47575, mid, np.where(p < 0.5, tail, -tail))
    return z.astype(np.float32)


def _gaussian(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,) float32 standard normal draws: a uniform 16-bit integer each, through the quantile
    table (``rng.standard_normal`` is several times slower; the table reaches ±4.3 σ)."""
    return np.take(_normal_quantiles(), np.frombuffer(rng.bytes(2 * n), "<u2"))


@dataclass(kw_only=True)
class LidarScan:
    """One sweep: ``points (N, 4) float32`` (rig frame) and ``object_index (N,) int32`` (-1 background)."""

    points: np.ndarray
    object_index: np.ndarray


def simulate_lidar(scene: Scene, rig: SensorRig, rng: np.random.Generator) -> LidarScan:
    """Ray-cast one sweep of ``rig``'s LiDAR through ``scene`` (points in scan order)."""
    grid = rig.lidar_rays
    origin = grid.origin
    buf = HitBuffer.with_ground(grid)
    prims = scene.prims
    street = StreetAxes(grid, scene.frame.rotation)
    cast_windows(buf, grid, prims, lidar_windows(prims.bounding_corners(), rig), street)
    # Per ray: cosine of the angle of incidence and the face code (glass windows drop more).
    surfaces = primitive_surfaces(buf, grid, prims)
    cos_all = np.abs(grid.planes[2]).reshape(-1).copy()  # the ground's normal is up
    face_all = np.zeros(cos_all.shape, np.int8)
    for rows in surfaces.chunk_slices():
        chunk = surfaces.chunk(rows)
        face_all[chunk.at] = chunk.face
        d_hit = np.take(grid.flat_dirs, chunk.at, axis=0)
        cos_all[chunk.at] = np.abs(np.einsum("ni,ni->n", chunk.normal, d_hit))
    t_all = buf.t.reshape(-1)
    keep = np.flatnonzero(t_all <= rig.max_range)
    n = keep.size
    t, prim, cos_inc = t_all[keep], buf.prim.reshape(-1)[keep], cos_all[keep]
    refl = np.empty(n, np.float32)
    obj = prim >= 0
    refl[obj] = prims.reflectivity[prim[obj]]
    ground = np.flatnonzero(prim == GROUND)
    if ground.size:
        at = keep[ground]
        x = origin[0] + t[ground] * np.take(grid.planes[0].reshape(-1), at)
        y = origin[1] + t[ground] * np.take(grid.planes[1].reshape(-1), at)
        mat = scene.layout.ground_material(*scene.frame.to_road(x, y))
        table = np.zeros(int(max(Material)) + 1, np.float32)
        for key, value in GROUND_REFLECTIVITY.items():
            table[key] = value
        refl[ground] = table[mat] * rng.uniform(0.75, 1.25, ground.size).astype(np.float32)
    material = np.full(n, -1, np.int32)
    material[obj] = prims.material[prim[obj]]
    # Dropout: base rate, far and dark surfaces, grazing incidence, glass.
    p_drop = 0.02 + 0.5 * np.clip(t / rig.max_range, 0, 1) ** 3 * (1.2 - refl)
    p_drop += 0.6 * np.clip(0.12 - cos_inc, 0, None) / 0.12
    glass = (material == Material.CAR_GLASS) & (face_all[keep] != 2)  # windows, not the roof
    p_drop[glass] = 0.75
    survive = np.flatnonzero(rng.random(n, dtype=np.float32) >= np.clip(p_drop, 0, 1))
    m = survive.size
    t, refl, cos_inc, prim = t[survive], refl[survive], cos_inc[survive], prim[survive]
    t_noisy = t + _gaussian(rng, m) * np.float32(RANGE_NOISE)
    rays = keep[survive]
    xyz = [origin[i] + t_noisy * np.take(grid.planes[i].reshape(-1), rays) for i in range(3)]
    intensity = refl * (0.3 + 0.7 * cos_inc) * (1.0 / (1.0 + (t / 120.0) ** 2))
    intensity += _gaussian(rng, m) * np.float32(0.015)
    intensity = np.round(np.clip(intensity, 0.0, 0.99), 2)
    points = cv2.merge([*xyz, intensity.astype(np.float32)]).reshape(m, 4)
    object_index = np.where(prim >= 0, prims.object_index[np.maximum(prim, 0)], -1)
    return LidarScan(points=points, object_index=object_index.astype(np.int32))
