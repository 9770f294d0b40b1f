"""Calibration noise: a camera–LiDAR misalignment applied to ``Tr_velo_to_cam`` only.

As DESIGN.md fixes it: a rotation from three independent zero-mean normal angles (radians,
about the camera's x, y and z axes) composed on the left of ``Tr_velo_to_cam``, and an
independent zero-mean normal translation per axis (metres, camera frame), seeded per frame so
that a run is reproducible::

    Tr' = [R_n @ R | R_n @ t + t_n]
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from cod_core.geometry.calibration import Calibration, rotation_from_angles


def frame_seed(seed: int, frame_id: str) -> int:
    """A stable 63-bit seed for ``frame_id`` under the run seed ``seed`` (independent of PYTHONHASHSEED)."""
    digest = hashlib.sha256(f"{int(seed)}:{frame_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


@dataclass(frozen=True, kw_only=True)
class CalibrationNoise:
    """Normal calibration noise.

    Attributes:
        rotation_std: standard deviations (radians) of the angles about camera x, y, z.
        translation_std: standard deviations (metres) of the translation along camera x, y, z.
        seed: run seed; each frame's draw is seeded by ``frame_seed(seed, frame_id)``.
    """

    rotation_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    translation_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("rotation_std", "translation_std"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 3 or any(v < 0 or not np.isfinite(v) for v in value):
                raise ValueError(f"{name} must be three finite non-negative numbers, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def isotropic(
        cls, *, rotation_deg: float = 0.0, translation_m: float = 0.0, seed: int = 0
    ) -> CalibrationNoise:
        """The same standard deviation on every axis; rotation given in degrees."""
        r = float(np.deg2rad(rotation_deg))
        return cls(rotation_std=(r, r, r), translation_std=(translation_m,) * 3, seed=seed)

    @property
    def is_zero(self) -> bool:
        return not any(self.rotation_std) and not any(self.translation_std)

    def sample(self, frame_id: str, *, draw: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The frame's draw: ``(angles (3,) radians, translation (3,) metres)``.

        ``draw``: None for the frame's one reproducible draw (evaluation); an integer (a training
        epoch) for another independent, equally reproducible draw of the same frame.
        """
        key = frame_id if draw is None else f"{frame_id}#draw{int(draw)}"
        rng = np.random.default_rng(frame_seed(self.seed, key))
        angles = rng.normal(0.0, 1.0, 3) * np.asarray(self.rotation_std)
        translation = rng.normal(0.0, 1.0, 3) * np.asarray(self.translation_std)
        return angles, translation

    def apply(self, calib: Calibration, frame_id: str, *, draw: int | None = None) -> Calibration:
        """``calib`` with the frame's noisy ``Tr_velo_to_cam`` (of draw ``draw``, see
        :meth:`sample`); zero noise returns ``calib`` itself."""
        if self.is_zero:
            return calib
        angles, translation = self.sample(frame_id, draw=draw)
        R_n = rotation_from_angles(angles)
        Tr = calib.Tr_velo_to_cam
        noisy = np.concatenate([R_n @ Tr[:, :3], (R_n @ Tr[:, 3] + translation)[:, None]], axis=1)
        return calib.with_tr_velo_to_cam(noisy)

    def to_dict(self) -> dict[str, object]:
        return {
            "rotation_std_rad": list(self.rotation_std),
            "translation_std_m": list(self.translation_std),
            "seed": self.seed,
        }
