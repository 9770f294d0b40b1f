"""A spinning multi-beam LiDAR: every beam × azimuth ray cast against the scene at once.

Returns points ``(x, y, z, intensity)`` in the rig frame with range noise, dropout (more on glass,
dark and grazing surfaces and far away) and an intensity from the surface's reflectivity and the
angle of incidence, quantized to 0.01 as in KITTI's velodyne files.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(kw_only=True)
class LidarScan:
    """One sweep: ``points (N, 4) float32`` (rig frame) and ``object_index (N,) int32`` (-1 background)."""

    points: np.ndarray
    object_index: np.ndarray


def simulate_lidar(scene: Scene, rig: SensorRig, rng: np.random.Generator) -> LidarScan:
    """Ray-cast one sweep of ``rig``'s LiDAR through ``scene``."""
    grid = rig.lidar_rays
    origin = grid.origin
    buf = HitBuffer.with_ground(grid)
    prims = scene.prims
    street = StreetAxes(grid, scene.frame.rotation)
    cast_windows(buf, grid, prims, lidar_windows(prims.bounding_corners(), rig), street)
    surfaces = primitive_surfaces(buf, grid, prims, parts=False)
    n_rays = buf.t.size
    normal = np.zeros((n_rays, 3), np.float32)
    normal[:, 2] = 1.0
    face = np.zeros(n_rays, np.int8)
    normal[surfaces.at], face[surfaces.at] = surfaces.normals(prims)
    t_all = buf.t.reshape(-1)
    keep = np.flatnonzero(t_all <= rig.max_range)
    n = keep.size
    t, prim, normal = t_all[keep], buf.prim.reshape(-1)[keep], normal[keep]
    d = grid.flat_dirs[keep]
    point = origin[None, :] + t[:, None] * d
    refl = np.empty(n, np.float32)
    obj = prim >= 0
    refl[obj] = prims.reflectivity[prim[obj]]
    ground = prim == GROUND
    if ground.any():
        s, dd = scene.frame.to_road(point[ground, 0], point[ground, 1])
        mat = scene.layout.ground_material(s, dd)
        table = np.zeros(int(max(Material)) + 1, np.float32)
        for key, value in GROUND_REFLECTIVITY.items():
            table[key] = value
        refl[ground] = table[mat] * rng.uniform(0.75, 1.25, int(ground.sum())).astype(np.float32)
    cos_inc = np.abs(np.einsum("ni,ni->n", normal, d)).astype(np.float32)
    material = np.full(n, -1, np.int32)
    material[obj] = prims.material[prim[obj]]
    # Dropout: base rate, far and dark surfaces, grazing incidence, glass.
    p_drop = 0.02 + 0.5 * np.clip(t / rig.max_range, 0, 1) ** 3 * (1.2 - refl)
    p_drop += 0.6 * np.clip(0.12 - cos_inc, 0, None) / 0.12
    glass = (material == Material.CAR_GLASS) & (face[keep] != 2)  # windows, not the roof
    p_drop[glass] = 0.75
    survive = rng.random(n) >= np.clip(p_drop, 0, 1)
    t_noisy = t + rng.normal(0.0, RANGE_NOISE, n).astype(np.float32)
    xyz = origin[None, :] + t_noisy[:, None] * d
    intensity = refl * (0.3 + 0.7 * cos_inc) * (1.0 / (1.0 + (t / 120.0) ** 2))
    intensity = intensity + rng.normal(0.0, 0.015, n).astype(np.float32)
    intensity = np.round(np.clip(intensity, 0.0, 0.99), 2)
    points = np.concatenate([xyz, intensity[:, None]], axis=1).astype(np.float32)[survive]
    object_index = np.where(obj, prims.object_index[np.maximum(prim, 0)], -1).astype(np.int32)[
        survive
    ]
    return LidarScan(points=points, object_index=object_index)
