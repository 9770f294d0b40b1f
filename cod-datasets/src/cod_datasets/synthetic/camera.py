"""The camera: per-pixel ray casting through ``P2``, shading, sky, haze, blur and sensor noise.

Besides the image, the render keeps, for every labelled object, its mask as if nothing stood in
front of it (amodal, inside the image) and how many of those pixels are visible — the labels'
2D boxes, truncation and occlusion come from there.

Shading works region by region — the ground (its normal is up: one lookup of the shadow
rasters), each primitive's own pixels, the sky — and only the final exposure, blur and noise
pass over the whole image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cod_datasets.synthetic.culling import Window, camera_windows
from cod_datasets.synthetic.raycast import (
    GROUND,
    NO_HIT,
    HitBuffer,
    StreetAxes,
    cast_windows,
)
from cod_datasets.synthetic.rigs import SensorRig
from cod_datasets.synthetic.scene import Scene
from cod_datasets.synthetic.shadows import GroundShadows, ground_shadows
from cod_datasets.synthetic.sky import sky_colour
from cod_datasets.synthetic.surface import PrimitiveSurfaces, primitive_surfaces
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


def _cast_scene(scene: Scene, rig: SensorRig) -> tuple[HitBuffer, list[ObjectMask | None]]:
    grid = rig.camera_rays
    buf = HitBuffer.with_ground(grid)
    prims = scene.prims
    windows = camera_windows(prims.bounding_corners(), rig)
    owner = prims.object_index
    pairs = cast_windows(
        buf, grid, prims, windows, StreetAxes(grid, scene.frame.rotation), collect=owner >= 0
    )
    width = buf.t.shape[1]
    obj = owner[pairs.prim]
    order = np.argsort(obj, kind="stable")
    ray, obj = pairs.ray[order], obj[order]
    bounds = np.searchsorted(obj, np.arange(len(scene.objects) + 1))
    # Object index of the primitive seen at each pixel (-1: sky, ground or background).
    lookup = np.concatenate([[-1, -1], owner]).astype(np.int32)  # offset by 2
    masks: list[ObjectMask | None] = []
    for j in range(len(scene.objects)):
        mine = ray[bounds[j] : bounds[j + 1]]
        if mine.size == 0:
            masks.append(None)
            continue
        rows, cols = mine // width, mine % width
        window = (
            slice(int(rows.min()), int(rows.max()) + 1),
            slice(int(cols.min()), int(cols.max()) + 1),
        )
        amodal = np.zeros(
            (window[0].stop - window[0].start, window[1].stop - window[1].start), bool
        )
        amodal[rows - window[0].start, cols - window[1].start] = True
        seen = lookup[buf.prim[window] + 2] == j
        masks.append(ObjectMask(window=window, amodal=amodal, visible=seen & amodal))
    return buf, masks


def _shadows(scene: Scene, rig: SensorRig) -> GroundShadows:
    pole = rig.lidar_origin[2] > 1.0
    extent = (-5.0, 220.0, -90.0, 90.0) if pole else (-5.0, 110.0, -45.0, 45.0)
    return ground_shadows(scene, rig.ground_z, extent, 0.2 if pole else 0.1)


def _lit_with_fog(
    colour: np.ndarray, shade: np.ndarray, distance: np.ndarray, haze: float, horizon: np.ndarray
) -> np.ndarray:
    """``colour (n, 3)`` (albedo, in place) times ``shade (n,)``, blended towards the horizon
    colour with ``distance (n,)`` (aerial perspective)."""
    keep = np.exp(np.float32(-haze) * distance)  # share of the surface colour left
    colour *= (shade * keep)[:, None]
    colour += (np.float32(1.0) - keep)[:, None] * horizon[None]
    return colour


def _put_rows(dst: np.ndarray, at: np.ndarray, rows: np.ndarray) -> None:
    """``dst[at] = rows`` for (n, 3) float32 arrays, as whole 12-byte rows (3x faster)."""
    row = np.dtype((np.void, 12))
    dst.view(row).reshape(-1)[at] = np.ascontiguousarray(rows, np.float32).view(row).reshape(-1)


def _shade_ground(
    scene: Scene, rig: SensorRig, noise: NoiseBank, at: np.ndarray, t: np.ndarray, shadows
) -> tuple[np.ndarray, np.ndarray]:
    """Albedo (n, 3) and shading (n,) of the ground pixels ``at`` (normal up: ambient plus the
    sun where no shadow falls)."""
    grid = rig.camera_rays
    light = scene.lighting
    x = grid.origin[0] + t * grid.planes[0].reshape(-1)[at]
    y = grid.origin[1] + t * grid.planes[1].reshape(-1)[at]
    colour = ground_albedo(scene, noise, x, y, t)
    sun_block, contact = shadows().lookup(x, y)
    sun = np.float32(light.sun * max(light.sun_dir[2], 0.0))
    shade = np.float32(light.ambient) * (1.0 - np.float32(0.55) * contact)
    shade += sun * (1.0 - sun_block)
    return colour, shade


def _specular(part, spec, ndotl, light, rig: SensorRig) -> np.ndarray:
    """(n,) highlight and sky reflection weight of a shiny part's pixels."""
    L = light.sun_dir.astype(np.float32)
    view = -np.take(rig.camera_rays.flat_dirs, part.at, axis=0)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    nrm = part.normal
    half = view + L[None]
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    highlight = np.clip(np.einsum("ij,ij->i", half, nrm), 0.0, 1.0) ** 40
    reflect = np.clip(1.0 - np.abs(np.einsum("ij,ij->i", view, nrm)), 0, 1) ** 3
    return spec * (light.sun * highlight * 1.5 * (ndotl > 0) + 0.25 * reflect)


def _shade_primitives(
    scene: Scene, rig: SensorRig, noise: NoiseBank, surfaces: PrimitiveSurfaces, shadows
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (m, 3), shading (m,) and specular weight (m,) of the pixels of every primitive
    (grouped as in ``surfaces``)."""
    light = scene.lighting
    m = len(surfaces.at)
    colour = np.empty((m, 3), np.float32)
    ndotl = np.empty(m, np.float32)
    up = np.empty(m, np.float32)
    gloss = np.zeros(m, np.float32)
    shader = PrimitiveShader(scene, noise)
    L = light.sun_dir.astype(np.float32)
    z = np.array([0.0, 0.0, 1.0], np.float32)
    for part in surfaces.parts:
        rows = part.rows
        colour[rows], spec = shader(part)
        ndotl[rows] = part.normal_dot(L)
        up[rows] = part.normal_dot(z)
        if np.any(spec):
            gloss[rows] = _specular(part, spec, ndotl[rows], light, rig)
    np.maximum(ndotl, 0.0, out=ndotl)
    shade = np.float32(light.ambient * 0.6) + np.float32(light.ambient * 0.4) * up
    point = surfaces.point
    low = np.flatnonzero(point[:, 2] < rig.ground_z + 0.2)
    if low.size:
        sun_block, contact = shadows().lookup(point[low, 0], point[low, 1])
        shade[low] *= 1.0 - np.float32(0.55) * contact
        ndotl[low] *= 1.0 - sun_block
    shade += np.float32(light.sun) * ndotl
    return colour, shade, gloss


class _Lazy:
    """The shadow rasters, made on first use (a frame without low surfaces needs none)."""

    def __init__(self, scene: Scene, rig: SensorRig) -> None:
        self.scene, self.rig, self.value = scene, rig, None

    def __call__(self) -> GroundShadows:
        if self.value is None:
            self.value = _shadows(self.scene, self.rig)
        return self.value


def render_camera(scene: Scene, rig: SensorRig, rng: np.random.Generator) -> CameraRender:
    """Render ``scene`` through ``rig``'s camera."""
    buf, masks = _cast_scene(scene, rig)
    grid = rig.camera_rays
    h, w = rig.image_size
    light = scene.lighting
    horizon = light.sky_horizon.astype(np.float32)
    noise = NoiseBank(scene.texture_seed)
    shadows = _Lazy(scene, rig)
    prim = buf.prim.reshape(-1)
    t_flat = buf.t.reshape(-1)
    dir_norm = rig.pixel_dir_norm.reshape(-1)
    colour = np.empty((h * w, 3), np.float32)
    ground = np.flatnonzero(prim == GROUND)
    if ground.size:
        t = t_flat[ground]
        albedo, shade = _shade_ground(scene, rig, noise, ground, t, shadows)
        lit = _lit_with_fog(albedo, shade, t * dir_norm[ground], light.haze, horizon)
        _put_rows(colour, ground, lit)
    surfaces = primitive_surfaces(buf, grid, scene.prims)
    if len(surfaces.at):
        albedo, shade, gloss = _shade_primitives(scene, rig, noise, surfaces, shadows)
        distance = surfaces.t * dir_norm[surfaces.at]
        lit = _lit_with_fog(albedo, shade, distance, light.haze, horizon)
        shiny = np.flatnonzero(gloss)
        keep = np.exp(np.float32(-light.haze) * distance[shiny])
        lit[shiny] += (gloss[shiny] * keep)[:, None] * horizon[None]
        _put_rows(colour, surfaces.at, lit)
    sky = np.flatnonzero(prim == NO_HIT)
    _put_rows(colour, sky, sky_colour(rig, light, noise, sky))
    # Exposure, white balance, vignetting, optics blur, sensor noise, gamma.
    gain = light.exposure * rng.uniform(0.95, 1.05, 3) * 255.0
    image = cv2.multiply(colour.reshape(h, w, 3), rig.vignette)
    image = cv2.multiply(image, (*(float(g) for g in gain), 0.0))
    image = cv2.GaussianBlur(image, (0, 0), float(rng.uniform(0.5, 0.85)))
    encoded = cv2.convertScaleAbs(cv2.max(image, 0.0))  # rounds and saturates to 0..255
    # Sensor noise: a uniform byte per value looked up in the noise quantiles, added in two
    # saturating 8-bit steps (the positive and the negative part).
    raw = np.frombuffer(rng.bytes(encoded.size), np.uint8).reshape(encoded.shape)
    encoded = cv2.subtract(cv2.add(encoded, cv2.LUT(raw, _NOISE_UP)), cv2.LUT(raw, _NOISE_DOWN))
    return CameraRender(image=cv2.LUT(encoded, _GAMMA), masks=masks)


def _triangular_quantiles(half_width: float) -> np.ndarray:
    """(256,) float32 quantiles of a symmetric triangular distribution on ±``half_width``: a
    uniform byte looked up here is triangular sensor noise."""
    p = (np.arange(256) + 0.5) / 256
    low = -half_width + half_width * np.sqrt(2 * p)
    high = half_width - half_width * np.sqrt(2 * (1 - p))
    return np.where(p < 0.5, low, high).astype(np.float32)


#: Sensor noise: triangular, std ≈ 3 grey levels (half width 3·√6), in whole grey levels.
_NOISE = np.round(_triangular_quantiles(3.0 * np.sqrt(6.0))).astype(np.int16)
_NOISE_UP = np.clip(_NOISE, 0, None).astype(np.uint8)
_NOISE_DOWN = np.clip(-_NOISE, 0, None).astype(np.uint8)
_GAMMA = (np.clip((np.arange(256) / 255.0) ** (1 / 1.1), 0, 1) * 255 + 0.5).astype(np.uint8)
