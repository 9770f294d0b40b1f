"""The sky: a gradient from the horizon colour to the zenith colour, with clouds.

Where each pixel's ray points (its elevation and azimuth, hence the gradient weight and the cloud
texels) is the same for every frame of a rig, so it is computed once per rig.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from cod_datasets.synthetic.rigs import SensorRig
from cod_datasets.synthetic.scene import Lighting
from cod_datasets.synthetic.textures import NoiseBank, texel_index


@dataclass(frozen=True, kw_only=True)
class SkyGeometry:
    """Per pixel (flat): ``blend`` (horizon 0 → zenith 1) and the texel indices of the clouds."""

    blend: np.ndarray
    coarse: np.ndarray
    medium: np.ndarray


@lru_cache(maxsize=4)
def sky_geometry(rig: SensorRig) -> SkyGeometry:
    """The :class:`SkyGeometry` of ``rig``'s camera (cached per rig)."""
    dirs = rig.pixel_dirs.reshape(-1, 3).astype(np.float64)
    elevation = np.arcsin(np.clip(dirs[:, 2] / np.linalg.norm(dirs, axis=1), -1, 1))
    azimuth = np.arctan2(dirs[:, 1], dirs[:, 0])
    return SkyGeometry(
        blend=(np.clip(elevation / np.deg2rad(25.0), 0.0, 1.0) ** 0.6).astype(np.float32),
        coarse=texel_index(azimuth * 60.0, elevation * 300.0),
        medium=texel_index(azimuth * 200.0, elevation * 900.0),
    )


def sky_colour(rig: SensorRig, light: Lighting, noise: NoiseBank, at: np.ndarray) -> np.ndarray:
    """(n, 3) float32 sky colour of the pixels ``at`` (flat indices)."""
    geometry = sky_geometry(rig)
    blend = geometry.blend[at][:, None]
    horizon = light.sky_horizon.astype(np.float32)[None]
    top = light.sky_top.astype(np.float32)[None]
    colour = horizon + blend * (top - horizon)
    cloud = np.take(noise.coarse.reshape(-1), geometry.coarse[at])
    cloud += np.float32(0.5) * np.take(noise.medium.reshape(-1), geometry.medium[at])
    cover = np.clip((cloud - np.float32(0.6)) * np.float32(0.5), 0.0, 0.6)[:, None]
    colour *= np.float32(1.0) - cover
    colour += cover * np.float32(0.95)
    return colour
