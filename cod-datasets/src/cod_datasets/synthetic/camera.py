"""The camera: per-pixel ray casting through ``P2``, shading, sky, haze, blur and sensor noise.

Besides the image, the render keeps, for every labelled object, its mask as if nothing stood in
front of it (amodal, inside the image) and how many of those pixels are visible — the labels'
2D boxes, truncation and occlusion come from there.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cod_datasets.synthetic.culling import Window, camera_windows
from cod_datasets.synthetic.raycast import (
    HitBuffer,
    cast_ground,
    cast_primitive,
    surface_grid,
)
from cod_datasets.synthetic.rigs import SensorRig
from cod_datasets.synthetic.scene import Scene
from cod_datasets.synthetic.shadows import ground_shadows
from cod_datasets.synthetic.textures import NoiseBank, PrimitiveShader, ground_albedo


@dataclass(kw_only=True)
class ObjectMask:
    """Where one object is in the image: ``window`` (rows, cols) and masks of that window's shape."""

    window: Window
    amodal: np.ndarray
    visible: np.ndarray


@dataclass(kw_only=True)
class CameraRender:
    """``image (H, W, 3) uint8 RGB`` and one :class:`ObjectMask` (or None: not in view) per object."""

    image: np.ndarray
    masks: list[ObjectMask | None]


def _union(a: Window | None, b: Window) -> Window:
    if a is None:
        return b
    return (
        slice(min(a[0].start, b[0].start), max(a[0].stop, b[0].stop)),
        slice(min(a[1].start, b[1].start), max(a[1].stop, b[1].stop)),
    )


def _cast_scene(
    scene: Scene, rig: SensorRig
) -> tuple[HitBuffer, list[ObjectMask | None], list[list[Window]]]:
    dirs = rig.pixel_dirs
    origin = rig.camera_origin.astype(np.float32)
    buf = HitBuffer.empty(rig.image_size)
    cast_ground(buf, origin, dirs, rig.ground_z)
    prims = scene.prims
    windows = camera_windows(prims.bounding_corners(), rig)
    obj_windows: list[Window | None] = [None] * len(scene.objects)
    for k, win in enumerate(windows):
        j = int(prims.object_index[k])
        if win is not None and j >= 0:
            obj_windows[j] = _union(obj_windows[j], win)
    amodal = [
        None if w is None else np.zeros((w[0].stop - w[0].start, w[1].stop - w[1].start), bool)
        for w in obj_windows
    ]
    for k, win in enumerate(windows):
        if win is None:
            continue
        hit = cast_primitive(buf, origin, dirs, prims, k, *win)
        j = int(prims.object_index[k])
        if j >= 0:
            ow = obj_windows[j]
            r0, c0 = win[0].start - ow[0].start, win[1].start - ow[1].start
            amodal[j][r0 : r0 + hit.shape[0], c0 : c0 + hit.shape[1]] |= hit
    # Object index of the primitive seen at each pixel (-1: sky, ground or background).
    lookup = np.concatenate([[-1, -1], prims.object_index]).astype(np.int32)  # offset by 2
    masks: list[ObjectMask | None] = []
    for j, ow in enumerate(obj_windows):
        if ow is None or not amodal[j].any():
            masks.append(None)
            continue
        seen = lookup[buf.prim[ow] + 2] == j
        masks.append(ObjectMask(window=ow, amodal=amodal[j], visible=seen & amodal[j]))
    return buf, masks, [[] if w is None else [w] for w in windows]


def _sky(dirs: np.ndarray, scene: Scene, noise: NoiseBank) -> np.ndarray:
    light = scene.lighting
    norm = np.linalg.norm(dirs, axis=-1)
    elevation = np.arcsin(np.clip(dirs[..., 2] / norm, -1, 1))
    w = np.clip(elevation / np.deg2rad(25.0), 0.0, 1.0) ** 0.6
    colour = light.sky_horizon[None] * (1 - w[:, None]) + light.sky_top[None] * w[:, None]
    az = np.arctan2(dirs[..., 1], dirs[..., 0])
    cloud = noise.sample(noise.coarse, az * 60.0, elevation * 300.0) + 0.5 * noise.sample(
        noise.medium, az * 200.0, elevation * 900.0
    )
    cover = np.clip((cloud - 0.6) * 0.5, 0.0, 0.6)[:, None]
    return (colour * (1 - cover) + cover * 0.95).astype(np.float32)


def render_camera(scene: Scene, rig: SensorRig, rng: np.random.Generator) -> CameraRender:
    """Render ``scene`` through ``rig``'s camera."""
    buf, masks, windows = _cast_scene(scene, rig)
    dirs = rig.pixel_dirs
    origin = rig.camera_origin.astype(np.float32)
    h, w = rig.image_size
    noise = NoiseBank(scene.texture_seed)
    grid = surface_grid(buf, origin, dirs, scene.prims, windows)
    colour = np.zeros((h * w, 3), np.float32)
    spec = np.zeros(h * w, np.float32)
    ground_albedo(grid, scene, noise, colour)
    shader = PrimitiveShader(scene, noise)
    for part in grid.parts:
        colour[part.at], spec[part.at] = shader(part)
    light = scene.lighting
    L = light.sun_dir.astype(np.float32)
    ndotl = np.maximum(grid.normal @ L, 0.0)
    shade = (light.ambient * 0.6) + (light.ambient * 0.4) * grid.normal[:, 2]
    low = np.flatnonzero(grid.hit & (grid.point[:, 2] < rig.ground_z + 0.2))
    if low.size:
        pole = rig.lidar_origin[2] > 1.0
        extent = (-5.0, 220.0, -90.0, 90.0) if pole else (-5.0, 110.0, -45.0, 45.0)
        shadows = ground_shadows(scene, rig.ground_z, extent, 0.2 if pole else 0.1)
        sun_block, contact = shadows.lookup(grid.point[low, 0], grid.point[low, 1])
        shade[low] *= 1.0 - 0.55 * contact
        ndotl[low] *= 1.0 - sun_block
    shade += light.sun * ndotl
    colour *= shade[:, None]
    horizon = light.sky_horizon.astype(np.float32)
    shiny = np.flatnonzero(spec > 0)
    if shiny.size:
        view = -dirs.reshape(-1, 3)[shiny]
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        nrm = grid.normal[shiny]
        half = view + L[None]
        half /= np.linalg.norm(half, axis=1, keepdims=True)
        highlight = np.clip(np.sum(half * nrm, axis=1), 0.0, 1.0) ** 40
        reflect = np.clip(1.0 - np.abs(np.sum(view * nrm, axis=1)), 0, 1) ** 3
        gain = spec[shiny] * (light.sun * highlight * 1.5 * (ndotl[shiny] > 0) + 0.25 * reflect)
        colour[shiny] += gain[:, None] * horizon[None]
    fog = 1.0 - np.exp(np.float32(-light.haze) * grid.t * rig.pixel_dir_norm.reshape(-1))
    colour += fog[:, None] * (horizon[None] - colour)
    sky = np.flatnonzero(~grid.hit)
    colour[sky] = _sky(dirs.reshape(-1, 3)[sky], scene, noise)
    # Exposure, white balance, vignetting, optics blur, sensor noise, gamma.
    gain = (light.exposure * rng.uniform(0.95, 1.05, 3)).astype(np.float32)
    image = colour.reshape(h, w, 3) * rig.vignette * (gain * 255.0)[None, None]
    image = cv2.GaussianBlur(image, (0, 0), float(rng.uniform(0.5, 0.85)))
    # Sensor noise: triangular, std ≈ 3 grey levels (sum of two uniform bytes).
    raw = np.frombuffer(rng.bytes(2 * image.size), np.uint8).reshape(2, *image.shape)
    image += (raw[0].astype(np.float32) + raw[1] - 255.0) * np.float32(3.0 / 104.5)
    encoded = np.clip(image + 0.5, 0, 255).astype(np.uint8)
    return CameraRender(image=cv2.LUT(encoded, _GAMMA), masks=masks)


_GAMMA = (np.clip((np.arange(256) / 255.0) ** (1 / 1.1), 0, 1) * 255 + 0.5).astype(np.uint8)
