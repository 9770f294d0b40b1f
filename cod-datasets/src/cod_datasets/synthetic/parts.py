"""The parts labelled objects are built of: primitives in the object frame, and their palettes.

Object frame: x along the heading, y to the left, z up, metres. A part is placed in the rig frame
by the object's yaw and centre once the label box is fitted (``objects.fit_label``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cod_datasets.synthetic.primitives import (
    BOX,
    CORNER_SIGNS,
    CYLINDER,
    ELLIPSOID,
    Material,
    rotation_x,
)

#: Part codes (``Part.part``), free for shaders and diagnostics.
BODY, CABIN, WHEEL, LEG, TORSO, ARM, HEAD, FRAME, HANDLEBAR, BAG, SHOE = range(11)

PAINT = np.array(
    [
        [0.86, 0.86, 0.85],
        [0.62, 0.63, 0.64],
        [0.08, 0.08, 0.09],
        [0.33, 0.34, 0.36],
        [0.12, 0.18, 0.38],
        [0.55, 0.07, 0.07],
        [0.10, 0.26, 0.16],
        [0.70, 0.64, 0.52],
        [0.80, 0.55, 0.12],
    ]
)
PAINT_WEIGHTS = np.array([0.22, 0.2, 0.16, 0.14, 0.08, 0.07, 0.05, 0.05, 0.03])
CLOTH = np.array(
    [
        [0.08, 0.08, 0.1],
        [0.15, 0.2, 0.35],
        [0.45, 0.45, 0.47],
        [0.6, 0.1, 0.12],
        [0.85, 0.85, 0.82],
        [0.2, 0.35, 0.2],
        [0.5, 0.38, 0.25],
        [0.75, 0.6, 0.2],
    ]
)
SKIN = np.array([[0.88, 0.7, 0.58], [0.72, 0.52, 0.4], [0.45, 0.3, 0.22], [0.93, 0.78, 0.68]])
SHOES = np.array([[0.06, 0.06, 0.07], [0.25, 0.16, 0.1], [0.8, 0.8, 0.78], [0.2, 0.2, 0.22]])


@dataclass(kw_only=True)
class Part:
    """One primitive of an object, in the object frame (see ``primitives`` for the shapes)."""

    kind: int
    center: np.ndarray
    rot: np.ndarray
    size: np.ndarray
    material: Material
    color: np.ndarray
    reflectivity: float
    part: int


def box_part(center, half, material, color, refl, part, rot=None) -> Part:
    """A box with half extents ``half`` (3,), centred at ``center``, rotated by ``rot``."""
    return Part(
        kind=BOX,
        center=np.asarray(center, float),
        rot=np.eye(3) if rot is None else np.asarray(rot, float),
        size=np.asarray(half, float),
        material=material,
        color=np.asarray(color, float),
        reflectivity=refl,
        part=part,
    )


def segment(p0, p1, half_x, half_y, material, color, refl, part) -> Part:
    """A box from ``p0`` to ``p1`` (object frame, any direction but the x axis), cross-section
    ``2 half_x × 2 half_y``; its local x stays in the plane of the segment and the object's x."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    delta = p1 - p0
    length = float(np.linalg.norm(delta))
    z = delta / length
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(z, x), z], axis=1)
    return box_part((p0 + p1) / 2, (half_x, half_y, length / 2), material, color, refl, part, rot)


def wheel(x, y, z, radius, half_width, inner, color, refl) -> Part:
    """A wheel turning about the object's y axis; ``inner > 0`` leaves a hole (spoked wheel)."""
    return Part(
        kind=CYLINDER,
        center=np.array([x, y, z], float),
        rot=rotation_x(-np.pi / 2),  # cylinder axis along the object's y
        size=np.array([radius, inner, half_width]),
        material=Material.TYRE,
        color=np.asarray(color, float),
        reflectivity=refl,
        part=WHEEL,
    )


def head(center, radius, color) -> Part:
    """A head (skin, with hair on top and at the back: see ``textures``)."""
    return Part(
        kind=ELLIPSOID,
        center=np.asarray(center, float),
        rot=np.eye(3),
        size=np.array([radius * 0.92, radius * 0.8, radius]),
        material=Material.SKIN,
        color=np.asarray(color, float),
        reflectivity=0.3,
        part=HEAD,
    )


def part_extent(parts: list[Part]) -> tuple[np.ndarray, np.ndarray]:
    """``(low (3,), high (3,))`` of the parts in the object frame.

    Exact for boxes (their extremes are corners) and for cylinders and ellipsoids whose axes
    are the object's axes (every part here); conservative otherwise.
    """
    corners = []
    for p in parts:
        half = p.size.copy()
        if p.kind == CYLINDER:
            half[1] = half[0]
        corners.append((CORNER_SIGNS * half) @ p.rot.T + p.center)
    stacked = np.concatenate(corners)
    return stacked.min(axis=0), stacked.max(axis=0)
