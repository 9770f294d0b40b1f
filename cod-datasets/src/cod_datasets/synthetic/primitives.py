"""Scene geometry for the synthetic generator: canonical shapes placed by a rotation and a centre.

Every primitive is a canonical shape in its own local frame, placed in the sensor-rig frame (the
LiDAR frame: x forward, y left, z up, metres) by ``p_world = rot @ p_local + center``:

- ``BOX``: the box ``|x| <= a, |y| <= b, |z| <= c`` with ``size = (a, b, c)`` half extents.
- ``CYLINDER``: ``x² + y² <= r²``, ``|z| <= c`` with ``size = (r, r_inner, c)``; when
  ``r_inner > 0`` the end caps are rings (a bicycle wheel seen from the side has a hole).
- ``ELLIPSOID``: ``(x/a)² + (y/b)² + (z/c)² <= 1`` with ``size = (a, b, c)``.

The ground is not a primitive: it is the plane ``z = ground_z`` of the scene, intersected
analytically for every ray.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from cod_core.geometry.boxes import CORNER_SIGNS as BOX_CORNER_SIGNS

BOX, CYLINDER, ELLIPSOID = 0, 1, 2


class Material(IntEnum):
    """Surface kinds; the camera picks an albedo texture and the LiDAR a reflectivity from them."""

    SKY = 0
    ASPHALT = 1
    MARKING = 2
    PAVEMENT = 3
    GRASS = 4
    KERB = 5
    FACADE = 6
    ROOF = 7
    TRUNK = 8
    FOLIAGE = 9
    POLE = 10
    CAR_BODY = 11
    CAR_GLASS = 12
    TYRE = 13
    CLOTH = 14
    SKIN = 15
    HAIR = 16
    METAL = 17
    SIGN = 18
    WALL = 19


def rotation_z(yaw: float) -> np.ndarray:
    """(3, 3) rotation about +z by ``yaw`` radians (counter-clockwise seen from above)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_y(angle: float) -> np.ndarray:
    """(3, 3) rotation about +y by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_x(angle: float) -> np.ndarray:
    """(3, 3) rotation about +x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# Local bounding-box corner signs, in the corner order of cod_core.geometry.box_corners (so that
# cod_core.geometry.BOX_EDGES indexes the edges).
CORNER_SIGNS = BOX_CORNER_SIGNS


@dataclass(kw_only=True)
class PrimitiveSet:
    """Primitives as parallel arrays (built with :meth:`add`, then read by the ray casters).

    Attributes (P primitives):
        kind: (P,) int — ``BOX``, ``CYLINDER`` or ``ELLIPSOID``.
        center: (P, 3) local origin in the rig frame.
        rot: (P, 3, 3) rotation local → rig frame.
        size: (P, 3) shape parameters (see the module docstring).
        material: (P,) :class:`Material`.
        color: (P, 3) base albedo, RGB in [0, 1].
        reflectivity: (P,) LiDAR reflectivity in [0, 1] before texture and incidence effects.
        object_index: (P,) index of the labelled object the primitive belongs to, -1 for background.
        part: (P,) small int naming the part inside its object (0 body, 1 cabin, ... free use).
    """

    kind: list[int] = field(default_factory=list)
    center: list[np.ndarray] = field(default_factory=list)
    rot: list[np.ndarray] = field(default_factory=list)
    size: list[np.ndarray] = field(default_factory=list)
    material: list[int] = field(default_factory=list)
    color: list[np.ndarray] = field(default_factory=list)
    reflectivity: list[float] = field(default_factory=list)
    object_index: list[int] = field(default_factory=list)
    part: list[int] = field(default_factory=list)

    def add(
        self,
        *,
        kind: int,
        center: np.ndarray,
        rot: np.ndarray,
        size: np.ndarray,
        material: Material,
        color: np.ndarray,
        reflectivity: float,
        object_index: int = -1,
        part: int = 0,
    ) -> int:
        """Append one primitive; returns its index."""
        self.kind.append(int(kind))
        self.center.append(np.asarray(center, np.float64))
        self.rot.append(np.asarray(rot, np.float64))
        self.size.append(np.asarray(size, np.float64))
        self.material.append(int(material))
        self.color.append(np.asarray(color, np.float64))
        self.reflectivity.append(float(reflectivity))
        self.object_index.append(int(object_index))
        self.part.append(int(part))
        return len(self.kind) - 1

    def __len__(self) -> int:
        return len(self.kind)

    def truncate(self, n: int) -> None:
        """Drop every primitive from index ``n`` on (undo the last additions)."""
        for name in self.__dataclass_fields__:
            del getattr(self, name)[n:]

    def freeze(self) -> FrozenPrimitives:
        """The primitives as numpy arrays."""
        n = len(self)
        return FrozenPrimitives(
            kind=np.asarray(self.kind, np.int8).reshape(n),
            center=np.asarray(self.center, np.float64).reshape(n, 3),
            rot=np.asarray(self.rot, np.float64).reshape(n, 3, 3),
            size=np.asarray(self.size, np.float64).reshape(n, 3),
            material=np.asarray(self.material, np.int16).reshape(n),
            color=np.asarray(self.color, np.float32).reshape(n, 3),
            reflectivity=np.asarray(self.reflectivity, np.float32).reshape(n),
            object_index=np.asarray(self.object_index, np.int32).reshape(n),
            part=np.asarray(self.part, np.int16).reshape(n),
        )


@dataclass(kw_only=True, frozen=True)
class FrozenPrimitives:
    """:class:`PrimitiveSet` as arrays; see there for the fields."""

    kind: np.ndarray
    center: np.ndarray
    rot: np.ndarray
    size: np.ndarray
    material: np.ndarray
    color: np.ndarray
    reflectivity: np.ndarray
    object_index: np.ndarray
    part: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    def bounding_corners(self) -> np.ndarray:
        """(P, 8, 3) corners of each primitive's bounding box in the rig frame."""
        half = self.size.copy()
        cyl = self.kind == CYLINDER
        half[cyl, 1] = half[cyl, 0]  # r_inner is not an extent
        local = half[:, None, :] * CORNER_SIGNS[None]  # (P, 8, 3)
        return np.einsum("pij,pkj->pki", self.rot, local) + self.center[:, None, :]
