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
from functools import lru_cache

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
from cod_datasets.synthetic.shadows import GroundShadows, ground_shadows, raster_shape
from cod_datasets.synthetic.sky import sky_colour
from cod_datasets.synthetic.surface import CHUNK_ROWS, SurfaceChunk, primitive_surfaces
from cod_datasets.synthetic.textures import (
    NoiseBank,
    ground_albedo,
    primitive_albedo,
    texture_params,
)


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


def camera_hits(scene: Scene, rig: SensorRig) -> HitBuffer:
    """What each pixel of ``rig``'s camera sees first: ``t (H, W)`` (depth along the rectified
    camera's z axis; times :attr:`SensorRig.pixel_dir_norm` for metres) and ``prim (H, W)``
    (primitive index, or ``GROUND`` / ``NO_HIT``)."""
    return _cast_scene(scene, rig)[0]


def _shadow_extent(rig: SensorRig) -> tuple[tuple[float, float, float, float], float]:
    """Extent ``(x_min, x_max, y_min, y_max)`` and cell size of the shadow rasters of ``rig``."""
    if rig.lidar_origin[2] > 1.0:  # a pole: a longer and wider view
        return (-5.0, 220.0, -90.0, 90.0), 0.2
    return (-5.0, 110.0, -45.0, 45.0), 0.1


def _shadows(scene: Scene, rig: SensorRig) -> GroundShadows:
    extent, res = _shadow_extent(rig)
    return ground_shadows(scene, rig.ground_z, extent, res)


@dataclass(frozen=True, kw_only=True)
class GroundPixels:
    """Per camera ray (flat), what its ground hit is for every frame of a rig: ``x, y`` (rig
    frame), ``distance`` (metres) and ``cell`` (its cell of the shadow rasters)."""

    x: np.ndarray
    y: np.ndarray
    distance: np.ndarray
    cell: np.ndarray


@lru_cache(maxsize=4)
def ground_pixels(rig: SensorRig) -> GroundPixels:
    """The :class:`GroundPixels` of ``rig``'s camera (cached per rig)."""
    grid = rig.camera_rays
    t = np.where(np.isfinite(grid.ground_t), grid.ground_t, 0.0).reshape(-1)
    x = (grid.origin[0] + t * grid.planes[0].reshape(-1)).astype(np.float32)
    y = (grid.origin[1] + t * grid.planes[1].reshape(-1)).astype(np.float32)
    extent, res = _shadow_extent(rig)
    h, w = raster_shape(extent, res)
    j = np.clip((x - extent[0]) / res + 1, 0, w - 1).astype(np.int64)
    i = np.clip((y - extent[2]) / res + 1, 0, h - 1).astype(np.int64)
    return GroundPixels(
        x=x, y=y, distance=(t * rig.pixel_dir_norm.reshape(-1)).astype(np.float32), cell=i * w + j
    )


def _lit_with_fog(
    colour: np.ndarray,
    shade: np.ndarray,
    distance: np.ndarray,
    haze: float,
    horizon: np.ndarray,
    lens: np.ndarray,
) -> np.ndarray:
    """``colour (n, 3)`` (albedo, in place) times ``shade (n,)``, blended towards the horizon
    colour with ``distance (n,)`` (aerial perspective), times the lens factor ``lens (n,)``
    (vignetting and the scale to grey levels)."""
    keep = np.exp(np.float32(-haze) * distance)  # share of the surface colour left
    colour *= (shade * keep * lens)[:, None]
    colour += ((np.float32(1.0) - keep) * lens)[:, None] * horizon[None]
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
    light = scene.lighting
    pixels = ground_pixels(rig)
    colour = ground_albedo(scene, noise, pixels.x[at], pixels.y[at], t)
    sun_block, contact = shadows().at_cells(pixels.cell[at])
    sun = np.float32(light.sun * max(light.sun_dir[2], 0.0))
    shade = np.float32(light.ambient) * (1.0 - np.float32(0.55) * contact)
    shade += sun * (1.0 - sun_block)
    return colour, shade


def _specular(chunk: SurfaceChunk, rows: np.ndarray, spec, ndotl, light, rig) -> np.ndarray:
    """(k,) highlight and sky-reflection weight of the shiny ``rows`` of ``chunk``."""
    L = light.sun_dir.astype(np.float32)
    view = -np.take(rig.camera_rays.flat_dirs, chunk.at[rows], axis=0)
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    nrm = chunk.normal[rows]
    half = view + L[None]
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    highlight = np.clip(np.einsum("ij,ij->i", half, nrm), 0.0, 1.0) ** 40
    reflect = np.clip(1.0 - np.abs(np.einsum("ij,ij->i", view, nrm)), 0, 1) ** 3
    return spec * (light.sun * highlight * 1.5 * (ndotl > 0) + 0.25 * reflect)


def _shade_chunk(
    scene: Scene, rig: SensorRig, noise: NoiseBank, chunk: SurfaceChunk, params, shadows
) -> np.ndarray:
    """Lit colour (n, 3) of a chunk of primitive pixels, haze included."""
    light = scene.lighting
    horizon = light.sky_horizon.astype(np.float32)
    colour, spec = primitive_albedo(scene, noise, chunk, params)
    ndotl = chunk.normal_dot(light.sun_dir)
    up = chunk.normal_dot(np.array([0.0, 0.0, 1.0]))
    spec = np.broadcast_to(np.asarray(spec, np.float32), ndotl.shape)
    shiny = np.flatnonzero(spec) if spec.any() else np.zeros(0, np.int64)
    if shiny.size:
        gloss = _specular(chunk, shiny, spec[shiny], ndotl[shiny], light, rig)
    np.maximum(ndotl, 0.0, out=ndotl)
    shade = np.float32(light.ambient * 0.6) + np.float32(light.ambient * 0.4) * up
    point = chunk.point
    low = np.flatnonzero(point[:, 2] < rig.ground_z + 0.2)
    if low.size:
        sun_block, contact = shadows().lookup(point[low, 0], point[low, 1])
        shade[low] *= 1.0 - np.float32(0.55) * contact
        ndotl[low] *= 1.0 - sun_block
    shade += np.float32(light.sun) * ndotl
    distance = chunk.t * rig.pixel_dir_norm.reshape(-1)[chunk.at]
    lens = rig.lens_gain[chunk.at]
    lit = _lit_with_fog(colour, shade, distance, light.haze, horizon, lens)
    if shiny.size:
        keep = np.exp(np.float32(-light.haze) * distance[shiny])
        lit[shiny] += (gloss * keep * lens[shiny])[:, None] * horizon[None]
    return lit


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
    colour = np.empty((h * w, 3), np.float32)
    ground = np.flatnonzero(prim == GROUND)
    for start in range(0, ground.size, CHUNK_ROWS):
        at = ground[start : start + CHUNK_ROWS]
        t = t_flat[at]
        albedo, shade = _shade_ground(scene, rig, noise, at, t, shadows)
        lens = rig.lens_gain[at]
        distance = ground_pixels(rig).distance[at]
        lit = _lit_with_fog(albedo, shade, distance, light.haze, horizon, lens)
        _put_rows(colour, at, lit)
    surfaces = primitive_surfaces(buf, grid, scene.prims)
    params = texture_params(scene)
    for rows in surfaces.chunk_slices():
        chunk = surfaces.chunk(rows)
        _put_rows(colour, chunk.at, _shade_chunk(scene, rig, noise, chunk, params, shadows))
    sky = np.flatnonzero(prim == NO_HIT)
    sky_lit = sky_colour(rig, light, noise, sky)
    sky_lit *= rig.lens_gain[sky][:, None]
    _put_rows(colour, sky, sky_lit)
    # The colours are grey levels, vignetting included. Optics blur, sensor noise, then the
    # exposure and white balance of this frame with the gamma curve, as one look-up table.
    gain = light.exposure * rng.uniform(0.95, 1.05, 3)
    image = cv2.GaussianBlur(colour.reshape(h, w, 3), (0, 0), float(rng.uniform(0.5, 0.85)))
    encoded = cv2.convertScaleAbs(cv2.max(image, 0.0))  # rounds and saturates to 0..255
    # Sensor noise: a uniform byte per value looked up in the noise quantiles, added in two
    # saturating 8-bit steps (the positive and the negative part).
    raw = np.frombuffer(rng.bytes(encoded.size), np.uint8).reshape(encoded.shape)
    encoded = cv2.subtract(cv2.add(encoded, cv2.LUT(raw, _NOISE_UP)), cv2.LUT(raw, _NOISE_DOWN))
    return CameraRender(image=cv2.LUT(encoded, _tone_curve(gain)), masks=masks)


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


def _tone_curve(gain: np.ndarray) -> np.ndarray:
    """(256, 1, 3) uint8 look-up table: grey level × per-channel ``gain (3,)``, gamma 1/1.1."""
    level = np.arange(256, dtype=np.float64)[:, None] * np.asarray(gain)[None, :] / 255.0
    return (np.clip(level, 0, 1) ** (1 / 1.1) * 255 + 0.5).astype(np.uint8).reshape(256, 1, 3)
