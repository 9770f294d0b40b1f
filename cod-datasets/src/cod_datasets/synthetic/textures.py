"""Procedural albedo of every surface the camera sees (RGB in [0, 1], before lighting).

Textures are functions of the hit point, the primitive-local point and the face, with value noise
from a per-frame seed: asphalt grain and patches, lane paint, paving tiles, grass, facades with
windows, glass with pillars, head- and tail-lights, number plates, hair. The ground is textured on
its own pixels; every primitive on the pixels it won (no passes over the whole image).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cod_datasets.synthetic.primitives import Material
from cod_datasets.synthetic.scene import Scene
from cod_datasets.synthetic.surface import SurfaceChunk

_NOISE_SIZE = 256


class NoiseBank:
    """Tileable value noise (256×256, mean 0, std ≈ 1) at a few frequencies, from one seed."""

    def __init__(self, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.fine = self._make(rng, 128)
        self.medium = self._make(rng, 32)
        self.coarse = self._make(rng, 8)

    @staticmethod
    def _make(rng: np.random.Generator, cells: int) -> np.ndarray:
        grid = rng.standard_normal((cells, cells)).astype(np.float32)
        # Cubic upsampling of the grid wrapped by two cells (what the cubic kernel reaches), so
        # the table tiles seamlessly.
        factor = _NOISE_SIZE // cells
        side = (cells + 4) * factor
        big = cv2.resize(np.pad(grid, 2, mode="wrap"), (side, side), interpolation=cv2.INTER_CUBIC)
        out = big[2 * factor : 2 * factor + _NOISE_SIZE, 2 * factor : 2 * factor + _NOISE_SIZE]
        return ((out - out.mean()) / (out.std() + 1e-6)).astype(np.float32)

    @staticmethod
    def sample(table: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``table`` at integer texel ``(v, u)``, tiled (values are truncated toward zero)."""
        return np.take(table.reshape(-1), texel_index(u, v))


def texel_index(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Flat index of texel ``(v, u)`` in a tiled 256 × 256 table (coordinates truncated)."""
    iu = u.astype(np.int32)
    iu &= _NOISE_SIZE - 1
    iv = v.astype(np.int32)
    iv &= _NOISE_SIZE - 1
    iv <<= 8
    iv |= iu
    return iv


def _frac(x: np.ndarray) -> np.ndarray:
    return x - np.floor(x)


def ground_albedo(
    scene: Scene, noise: NoiseBank, x: np.ndarray, y: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """(n, 3) albedo of ground points ``(x, y)`` (rig frame) seen at ray parameter ``t``:
    asphalt with grain and patches, lane paint, paving tiles, grass."""
    s, d = scene.frame.to_road(x, y)
    material = scene.layout.ground_material(s, d)
    near = np.clip(np.float32(1.0) - t / np.float32(30.0), 0.0, 1.0)
    fine = noise.sample(noise.fine, s * 30.0, d * 30.0) * near
    medium = noise.sample(noise.medium, s * 5.0, d * 5.0)
    coarse = noise.sample(noise.coarse, s * 0.8, d * 0.8)
    grey = 0.3 + 0.03 * fine + 0.02 * medium - 0.045 * (coarse > 1.0)
    colour = grey[:, None] * np.array([1.0, 1.0, 1.03], np.float32)
    line = np.flatnonzero(material == Material.MARKING)
    colour[line] = (0.8 + 0.04 * fine[line] - 0.1 * (medium[line] > 1.2))[:, None]
    grass = np.flatnonzero(material == Material.GRASS)
    colour[grass] = (1.0 + 0.2 * fine[grass] + 0.18 * medium[grass])[:, None] * np.array(
        [0.27, 0.35, 0.14], np.float32
    )
    paved = np.flatnonzero(material == Material.PAVEMENT)
    tile = (np.minimum(_frac(s[paved] / 0.4), _frac(d[paved] / 0.4)) < 0.06) & (t[paved] < 35)
    colour[paved] = (0.58 * (1.0 + 0.05 * fine[paved]) - 0.1 * tile)[:, None] * np.array(
        [1.0, 0.98, 0.95], np.float32
    )
    return colour


_NOISY: dict[int, tuple[float, float]] = {
    int(Material.FOLIAGE): (0.4, 14.0),
    int(Material.TRUNK): (0.15, 20.0),
    int(Material.WALL): (0.12, 8.0),
    int(Material.POLE): (0.04, 4.0),
    int(Material.CLOTH): (0.06, 20.0),
    int(Material.METAL): (0.05, 10.0),
    int(Material.SIGN): (0.02, 4.0),
    int(Material.KERB): (0.05, 8.0),
}


@dataclass(kw_only=True)
class MaterialRows:
    """Rows of one material, with their primitives' values repeated per row: ``base (n, 3)``
    colour, ``size (n, 3)``, ``params (n, 4)`` (per-primitive random numbers: window spacing,
    tints, ...)."""

    material: int
    local: np.ndarray
    face: np.ndarray
    point: np.ndarray
    base: np.ndarray
    size: np.ndarray
    params: np.ndarray


def texture_params(scene: Scene) -> np.ndarray:
    """(P, 4) float32 per-primitive texture parameters drawn from the texture seed: for facades
    ``1 / window spacing``, ``1 / storey height``, the window half width (as a share of the
    spacing) and the glass tint."""
    p = np.random.default_rng([scene.texture_seed, 7]).random((len(scene.prims), 4))
    spacing, storey, half_w = 2.2 + 1.2 * p[:, 0], 2.8 + 0.5 * p[:, 1], 0.18 + 0.1 * p[:, 2]
    return np.stack([1.0 / spacing, 1.0 / storey, half_w, p[:, 3]], axis=1).astype(np.float32)


def primitive_albedo(
    scene: Scene, noise: NoiseBank, chunk: SurfaceChunk, params: np.ndarray
) -> tuple[np.ndarray, np.ndarray | float]:
    """Albedo ``(n, 3)`` and specular weight (``(n,)`` or a scalar) of a chunk of primitive
    pixels (all of one material)."""
    prims = scene.prims
    rows = MaterialRows(
        material=chunk.material,
        local=chunk.local,
        face=chunk.face,
        point=chunk.point,
        base=np.take(prims.color, chunk.prim, axis=0),
        size=np.take(prims.size.astype(np.float32), chunk.prim, axis=0),
        params=np.take(params, chunk.prim, axis=0),
    )
    return _albedo(rows, scene, noise)


def _albedo(mat: MaterialRows, scene: Scene, noise: NoiseBank):
    material, loc, face, base, size = mat.material, mat.local, mat.face, mat.base, mat.size
    if material in _NOISY:
        amp, scale = _NOISY[material]
        n = noise.sample(noise.fine, (loc[:, 0] + loc[:, 1]) * scale + 64, loc[:, 2] * scale + 64)
        base *= (1.0 + amp * n)[:, None]
        return base, 0.0
    if material == Material.PAVEMENT:
        s, d = scene.frame.to_road(mat.point[:, 0], mat.point[:, 1])
        tile = (np.minimum(_frac(s / 0.4), _frac(d / 0.4)) < 0.06) & (face == 2)
        grey = base[:, 0] * (1.0 + 0.04 * noise.sample(noise.fine, s * 30.0, d * 30.0)) - 0.1 * tile
        return grey[:, None] * np.array([1.0, 0.98, 0.95], np.float32), 0.0
    if material == Material.FACADE:
        return _facade(mat), 0.0
    if material == Material.CAR_BODY:
        return _body(loc, face, size, base), 0.35
    if material == Material.CAR_GLASS:
        return _cabin(loc, face, size, base)
    if material == Material.TYRE:
        radial = np.hypot(loc[:, 0], loc[:, 1]) / np.maximum(size[:, 0], 1e-6)
        rim = (face == 1) & (radial < 0.6) & (size[:, 1] == 0)
        base[rim] = (0.45, 0.45, 0.47)
        return base, 0.0
    if material == Material.SKIN:
        hair = (loc[:, 2] > 0.15 * size[:, 2]) | (loc[:, 0] < -0.35 * size[:, 0])
        base[hair] = (0.12, 0.08, 0.05)
        return base, 0.0
    return base, 0.0


def _facade(mat: MaterialRows) -> np.ndarray:
    """A grid of windows (spacing, storey height and tint per building), plinth and roof."""
    loc, face, size, p, colour = mat.local, mat.face, mat.size, mat.params, mat.base
    height = loc[:, 2] + size[:, 2]
    along = np.where(face == 0, loc[:, 1] + size[:, 1], loc[:, 0] + size[:, 0])
    a, b = _frac(along * p[:, 0]), _frac(height * p[:, 1])
    wall = face != 2
    inside = (height > 1.0) & (height < 2 * size[:, 2] - 0.6) & wall
    off = np.abs(a - 0.5)
    half_w = p[:, 2]
    window = (off < half_w) & (np.abs(b - 0.54) < 0.24) & inside
    frame = (off < half_w + 0.03) & (np.abs(b - 0.54) < 0.27) & inside & ~window
    colour[(height < 0.5) & wall] *= 0.7
    colour[frame] = 0.85
    tint = p[window, 3]
    glass = np.stack([0.14 + 0.08 * tint, 0.17 + 0.06 * tint, 0.22 + 0.05 * tint], axis=1)
    colour[window] = glass + (0.08 + 0.18 * b[window])[:, None]
    colour[~wall] = (0.34, 0.2, 0.16)
    return colour


def _body(loc, face, size, colour) -> np.ndarray:
    """Paint with head- and tail-lights, grille, number plates and darker sills."""
    y, z = loc[:, 1] / size[:, 1], loc[:, 2] / size[:, 2]
    end = face == 0
    front, back = end & (loc[:, 0] > 0), end & (loc[:, 0] < 0)
    lamp = (np.abs(y) > 0.55) & (np.abs(y) < 0.92) & (z > 0.2) & (z < 0.75)
    colour[front & lamp] = (0.92, 0.92, 0.88)
    colour[back & lamp] = (0.7, 0.05, 0.04)
    grille = front & (np.abs(y) < 0.45) & (z > -0.2) & (z < 0.45)
    colour[grille] *= 0.35
    colour[end & (np.abs(y) < 0.22) & (z > -0.55) & (z < -0.1)] = (0.9, 0.9, 0.86)
    colour[(face != 2) & (z < -0.7)] *= 0.55
    return colour


def _cabin(loc, face, size, colour) -> tuple[np.ndarray, np.ndarray]:
    """Glass with pillars between the windows and a painted roof."""
    x, y, z = loc[:, 0] / size[:, 0], loc[:, 1] / size[:, 1], loc[:, 2] / size[:, 2]
    side_glass = (face == 1) & (z < 0.8) & (np.abs(x) < 0.9) & (np.abs(x) > 0.05)
    end_glass = (face == 0) & (z < 0.8) & (z > -0.85) & (np.abs(y) < 0.88)
    glass = side_glass | end_glass
    colour[glass] = np.array([0.08, 0.1, 0.13], np.float32) + (0.06 * (z[glass] + 1))[:, None]
    return colour, np.where(glass, 0.6, 0.35).astype(np.float32)
