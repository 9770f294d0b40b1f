"""The camera's near field: the part of its view frustum within ``reach`` metres of the lens.

A pole-mounted camera (DAIR-V2X-I) must not stand inside a tree canopy or look at a wall of
leaves a few metres away: the background sampler (:func:`cod_datasets.synthetic.layout.
add_background`) drops any tree, pole, building or hedge that reaches into this volume.

The volume is represented by sample points: rays through a grid of pixels spanning the whole
image (edges included), sampled every ``step`` metres along each ray from the lens out to
``reach`` (distance along the ray, in the rig frame). A primitive touches the near field when one
of the points lies inside it. The grid is fine enough (about 0.5 m apart at 15 m) that no canopy
(radius ≥ 1.3 m), building or hedge fits between the points; a thin pole can, and covers only a
narrow strip of the image.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from cod_datasets.synthetic.primitives import BOX, CYLINDER, ELLIPSOID
from cod_datasets.synthetic.rigs import SensorRig

#: Default reach of the near field (metres from the lens), as issue 12 asks for DAIR.
NEAR_FIELD_REACH = 15.0


@dataclass(frozen=True, kw_only=True, eq=False)
class NearField:
    """Sample points of a camera's near field.

    Attributes:
        origin: (3,) the camera's optical centre, rig frame.
        points: (N, 3) float64 sample points inside the frustum, rig frame.
        reach: how far the near field extends along each ray (metres).
    """

    origin: np.ndarray
    points: np.ndarray
    reach: float

    @classmethod
    def of_camera(
        cls,
        rig: SensorRig,
        *,
        reach: float = NEAR_FIELD_REACH,
        columns: int = 25,
        rows: int = 15,
        step: float = 0.25,
    ) -> NearField:
        """The near field of ``rig``'s camera: ``columns × rows`` pixel rays, a point every
        ``step`` metres along each up to ``reach``."""
        h, w = rig.image_size
        u, v = np.meshgrid(np.linspace(0, w - 1, columns), np.linspace(0, h - 1, rows))
        pix = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3)
        d_rect = pix @ np.linalg.inv(rig.calib.P2[:, :3]).T
        dirs = d_rect @ rig.calib.rect_to_velo[:3, :3].T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        depths = np.arange(step, reach + 1e-9, step)
        points = rig.camera_origin[None, None, :] + depths[None, :, None] * dirs[:, None, :]
        return cls(
            origin=np.asarray(rig.camera_origin, np.float64),
            points=points.reshape(-1, 3),
            reach=float(reach),
        )

    def touches(self, *, kind: int, center: np.ndarray, rot: np.ndarray, size: np.ndarray) -> bool:
        """Whether the primitive (see :mod:`cod_datasets.synthetic.primitives`) holds a sample
        point of the near field."""
        center = np.asarray(center, np.float64)
        size = np.asarray(size, np.float64)
        extent = float(np.linalg.norm(size if kind != CYLINDER else (size[0], size[0], size[2])))
        if np.linalg.norm(center - self.origin) > self.reach + extent:
            return False
        local = (self.points - center) @ np.asarray(rot, np.float64)  # rot.T @ (p - c), per row
        if kind == BOX:
            inside = np.all(np.abs(local) <= size, axis=1)
        elif kind == CYLINDER:
            inside = (local[:, 0] ** 2 + local[:, 1] ** 2 <= size[0] ** 2) & (
                np.abs(local[:, 2]) <= size[2]
            )
        elif kind == ELLIPSOID:
            inside = np.sum((local / size) ** 2, axis=1) <= 1.0
        else:  # pragma: no cover - a new primitive kind must be added here
            raise ValueError(f"unknown primitive kind {kind}")
        return bool(inside.any())

    def touches_any(self, prims, start: int) -> bool:
        """Whether any primitive of ``prims`` (a :class:`PrimitiveSet`) from index ``start`` on
        touches the near field."""
        return any(
            self.touches(
                kind=prims.kind[i], center=prims.center[i], rot=prims.rot[i], size=prims.size[i]
            )
            for i in range(start, len(prims))
        )


@lru_cache(maxsize=8)
def near_field_of(rig: SensorRig) -> NearField:
    """The default :class:`NearField` of ``rig``'s camera (cached per rig)."""
    return NearField.of_camera(rig)


__all__ = ["NEAR_FIELD_REACH", "NearField", "near_field_of"]
