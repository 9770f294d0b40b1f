"""Labelled objects of the synthetic scenes: class-typical sizes and the parts they are built of.

An object's label is a LiDAR-frame box ``(x, y, z, dx, dy, dz, yaw)``; its parts are primitives
in the object frame (x along the heading, y left, z up, origin at the box centre) that stay
``MARGIN`` inside the box, so range noise does not push its LiDAR points out of the label.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cod_datasets.synthetic.primitives import (
    BOX,
    CYLINDER,
    ELLIPSOID,
    Material,
    rotation_x,
    rotation_y,
)

MARGIN = 0.02

#: (mean, std) of (length, width, height) in metres per class; KITTI training-set statistics.
CLASS_SIZES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "Car": ((3.88, 1.63, 1.53), (0.30, 0.08, 0.10)),
    "Van": ((5.08, 1.90, 2.21), (0.35, 0.09, 0.18)),
    "Truck": ((9.5, 2.5, 3.3), (1.5, 0.12, 0.3)),
    "Bus": ((11.0, 2.6, 3.2), (0.8, 0.08, 0.15)),
    "Pedestrian": ((0.80, 0.60, 1.73), (0.12, 0.06, 0.08)),
    "Cyclist": ((1.76, 0.60, 1.73), (0.10, 0.05, 0.07)),
}

_PAINT = np.array(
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
_PAINT_WEIGHTS = np.array([0.22, 0.2, 0.16, 0.14, 0.08, 0.07, 0.05, 0.05, 0.03])
_CLOTH = np.array(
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
_SKIN = np.array([[0.88, 0.7, 0.58], [0.72, 0.52, 0.4], [0.45, 0.3, 0.22], [0.93, 0.78, 0.68]])


@dataclass(kw_only=True)
class Part:
    """One primitive of an object, in the object frame."""

    kind: int
    center: np.ndarray
    rot: np.ndarray
    size: np.ndarray
    material: Material
    color: np.ndarray
    reflectivity: float
    part: int


@dataclass(kw_only=True)
class SceneObject:
    """A labelled object: its class name, LiDAR-frame box (7,) and parts in the object frame."""

    name: str
    box: np.ndarray
    parts: list[Part]


def sample_size(name: str, rng: np.random.Generator) -> np.ndarray:
    """(3,) ``(length, width, height)`` drawn from the class statistics, clipped to ±2.5 σ."""
    mean, std = (np.asarray(v) for v in CLASS_SIZES[name])
    return mean + np.clip(rng.standard_normal(3), -2.5, 2.5) * std


def _box_part(center, half, material, color, refl, part, rot=None) -> Part:
    return Part(
        kind=BOX,
        center=np.asarray(center, float),
        rot=np.eye(3) if rot is None else rot,
        size=np.asarray(half, float),
        material=material,
        color=np.asarray(color, float),
        reflectivity=refl,
        part=part,
    )


def _segment(p0, p1, half_x, half_y, material, color, refl, part) -> Part:
    """A box from ``p0`` to ``p1`` (object frame, both with y = their mean y), tilted in x–z."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    delta = p1 - p0
    length = float(np.linalg.norm(delta))
    angle = np.arctan2(delta[0], delta[2])
    return _box_part(
        (p0 + p1) / 2, (half_x, half_y, length / 2), material, color, refl, part, rotation_y(angle)
    )


def _wheel(x, y, z, radius, half_width, inner, color, refl) -> Part:
    return Part(
        kind=CYLINDER,
        center=np.array([x, y, z], float),
        rot=rotation_x(-np.pi / 2),  # cylinder axis along the object's y
        size=np.array([radius, inner, half_width]),
        material=Material.TYRE,
        color=np.asarray(color, float),
        reflectivity=refl,
        part=2,
    )


def car_parts(size: np.ndarray, rng: np.random.Generator, *, van: bool = False) -> list[Part]:
    """Body, cabin (glass) and four wheels filling a car (or van) box of ``size`` (l, w, h)."""
    l, w, h = size - 2 * MARGIN
    paint = _PAINT[rng.choice(len(_PAINT), p=_PAINT_WEIGHTS)] * rng.uniform(0.9, 1.05)
    paint = np.clip(paint, 0, 1)
    refl = float(0.12 + 0.35 * paint.mean() + rng.uniform(-0.04, 0.04))
    radius = min(0.2 * h + 0.02, 0.36) if not van else 0.34
    clearance = 0.04  # sills and bumpers reach down close to the road
    bottom = -h / 2
    body_top = bottom + (0.55 if not van else 0.5) * h
    parts = [
        _box_part(
            (0.0, 0.0, (bottom + clearance + body_top) / 2),
            (l / 2, w / 2, (body_top - bottom - clearance) / 2),
            Material.CAR_BODY,
            paint,
            refl,
            0,
        )
    ]
    cabin_len = (rng.uniform(0.46, 0.56) if not van else rng.uniform(0.72, 0.8)) * l
    cabin_x = -0.06 * l if not van else -(l - cabin_len) / 2 + 0.02
    cabin_half_w = w / 2 - rng.uniform(0.06, 0.1)
    parts.append(
        _box_part(
            (cabin_x, 0.0, (body_top + h / 2) / 2),
            (cabin_len / 2, cabin_half_w, (h / 2 - body_top) / 2),
            Material.CAR_GLASS,
            paint,
            refl,
            1,
        )
    )
    wheel_x = 0.5 * l - max(0.15 * l, radius + 0.08)
    half_width = 0.11
    wheel_y = w / 2 - half_width - 0.01
    for sx in (1, -1):
        for sy in (1, -1):
            parts.append(
                _wheel(
                    sx * wheel_x,
                    sy * wheel_y,
                    bottom + radius,
                    radius,
                    half_width,
                    0.0,
                    (0.05, 0.05, 0.05),
                    0.06,
                )
            )
    return parts


def pedestrian_parts(size: np.ndarray, rng: np.random.Generator) -> list[Part]:
    """Legs in a walking stance, torso, arms and head filling a pedestrian box."""
    l, w, h = size - 2 * MARGIN
    cloth_top = _CLOTH[rng.integers(len(_CLOTH))]
    cloth_leg = _CLOTH[rng.integers(len(_CLOTH))] * 0.8
    skin = _SKIN[rng.integers(len(_SKIN))]
    leg_len = 0.47 * h
    bottom = -h / 2
    hip_z = bottom + leg_len
    leg_half = 0.07
    stride = min(np.arcsin(min((l / 2 - leg_half) / leg_len, 0.6)), rng.uniform(0.05, 0.25))
    parts = []
    for side, sign in ((1, 1.0), (-1, -1.0)):
        angle = sign * stride
        foot = np.array([-np.sin(angle) * leg_len, side * 0.13, hip_z - np.cos(angle) * leg_len])
        parts.append(
            _segment(
                (0.0, side * 0.13, hip_z), foot, leg_half, 0.07, Material.CLOTH, cloth_leg, 0.2, 3
            )
        )
    head_r = 0.11 * h / 1.73
    shoulder_z = h / 2 - 2 * head_r - 0.05
    arm_half = 0.045
    torso_half_w = max(w / 2 - 2 * arm_half - 0.02, 0.12)
    parts.append(
        _box_part(
            (0.0, 0.0, (hip_z + shoulder_z) / 2),
            (0.12, torso_half_w, (shoulder_z - hip_z) / 2 + 0.03),
            Material.CLOTH,
            cloth_top,
            0.25,
            4,
        )
    )
    if rng.random() < 0.5:  # a backpack
        bag = _CLOTH[rng.integers(len(_CLOTH))] * 0.85
        parts.append(
            _box_part(
                (-0.2, 0.0, shoulder_z - 0.25),
                (0.08, torso_half_w * 0.85, 0.2),
                Material.CLOTH,
                bag,
                0.25,
                9,
            )
        )
    upper, fore = 0.17 * h, 0.16 * h
    reach = np.sin(stride) * leg_len  # the feet's reach along the heading
    for side, sign in ((1, -1.0), (-1, 1.0)):
        # Bent arms swinging against the legs: the elbow goes back, the hand forward, so each
        # side of the body spans the stride like the feet do (the silhouette fills its box).
        y = side * (torso_half_w + arm_half + 0.01)
        elbow_x = -sign * min(0.6 * reach, 0.8 * upper)
        elbow = np.array([elbow_x, y, shoulder_z - np.sqrt(upper**2 - elbow_x**2)])
        hand_x = sign * min(reach, 0.9 * fore)
        hand = elbow + np.array(
            [hand_x - elbow_x, 0.0, -np.sqrt(max(fore**2 - (hand_x - elbow_x) ** 2, 0.01))]
        )
        for a, b in (((0.0, y, shoulder_z), elbow), (elbow, hand)):
            parts.append(_segment(a, b, arm_half, arm_half, Material.CLOTH, cloth_top, 0.25, 5))
    parts.append(
        Part(
            kind=ELLIPSOID,
            center=np.array([0.01, 0.0, h / 2 - head_r]),
            rot=np.eye(3),
            size=np.array([head_r * 0.9, head_r * 0.8, head_r]),
            material=Material.SKIN,
            color=skin,
            reflectivity=0.3,
            part=6,
        )
    )
    return parts


def cyclist_parts(size: np.ndarray, rng: np.random.Generator) -> list[Part]:
    """Bicycle (ring wheels, frame, handlebar) and a rider leaning forward, filling a cyclist box."""
    l, w, h = size - 2 * MARGIN
    bottom = -h / 2
    radius = min(0.34, l / 4 - 0.02)
    wx = l / 2 - radius
    frame_color = _PAINT[rng.integers(len(_PAINT))]
    parts = [
        _wheel(sx * wx, 0.0, bottom + radius, radius, 0.025, radius - 0.05, (0.06, 0.06, 0.06), 0.1)
        for sx in (1, -1)
    ]
    hub_z = bottom + radius
    bracket = np.array([-0.05, 0.0, hub_z - 0.02])
    seat = np.array([-0.28 * l / 1.76 * 1.0, 0.0, hub_z + 0.55])
    head_tube = np.array([wx - 0.22, 0.0, hub_z + 0.5])
    for p0, p1 in (
        (bracket, seat),
        (bracket, head_tube),
        (seat, head_tube),
        (np.array([-wx, 0.0, hub_z]), bracket),
    ):
        parts.append(_segment(p0, p1, 0.025, 0.025, Material.METAL, frame_color, 0.4, 7))
    bar_z = head_tube[2] + 0.12
    parts.append(
        _box_part(
            (wx - 0.2, 0.0, bar_z),
            (0.03, min(0.25, w / 2), 0.03),
            Material.METAL,
            (0.1, 0.1, 0.1),
            0.35,
            8,
        )
    )
    if True:  # rear rack with two panniers
        bag = _CLOTH[rng.integers(len(_CLOTH))] * 0.9
        for side in (1, -1):
            parts.append(
                _box_part(
                    (-wx - radius + 0.2, side * (w / 2 - 0.07), hub_z + 0.22),
                    (0.2, 0.07, 0.17),
                    Material.CLOTH,
                    bag,
                    0.3,
                    9,
                )
            )
    cloth_top = _CLOTH[rng.integers(len(_CLOTH))]
    cloth_leg = _CLOTH[rng.integers(len(_CLOTH))] * 0.8
    skin = _SKIN[rng.integers(len(_SKIN))]
    head_r = 0.105
    hip = seat + np.array([0.0, 0.0, 0.08])
    shoulder = np.array([hip[0] + 0.3, 0.0, h / 2 - 2 * head_r - 0.06])
    parts.append(
        _segment(hip, shoulder, 0.12, min(0.19, w / 2 - 0.07), Material.CLOTH, cloth_top, 0.25, 4)
    )
    crank = float(rng.uniform(0, 2 * np.pi))
    for side, phase in ((1, 0.0), (-1, np.pi)):
        pedal = bracket + np.array(
            [0.17 * np.cos(crank + phase), 0.0, 0.17 * np.sin(crank + phase)]
        )
        knee = (hip + pedal) / 2 + np.array([0.22, side * 0.04, 0.08])
        y = side * 0.12
        for a, b in ((hip, knee), (knee, pedal)):
            parts.append(
                _segment(
                    a + np.array([0, y, 0]),
                    b + np.array([0, y, 0]),
                    0.06,
                    0.06,
                    Material.CLOTH,
                    cloth_leg,
                    0.2,
                    3,
                )
            )
    for side in (1, -1):
        y = side * min(0.2, w / 2 - 0.05)
        hand = np.array([wx - 0.2, y, bar_z + 0.03])
        parts.append(
            _segment(
                shoulder + np.array([0, y, 0]), hand, 0.04, 0.04, Material.CLOTH, cloth_top, 0.25, 5
            )
        )
    parts.append(
        Part(
            kind=ELLIPSOID,
            center=shoulder + np.array([0.06, 0.0, head_r + 0.05]),
            rot=np.eye(3),
            size=np.array([head_r * 0.95, head_r * 0.8, head_r]),
            material=Material.SKIN,
            color=skin,
            reflectivity=0.3,
            part=6,
        )
    )
    return parts


def part_extent(parts: list[Part]) -> tuple[np.ndarray, np.ndarray]:
    """``(low (3,), high (3,))`` of the parts' bounding boxes in the object frame."""
    from cod_datasets.synthetic.primitives import CORNER_SIGNS

    corners = []
    for p in parts:
        half = p.size.copy()
        if p.kind == CYLINDER:
            half[1] = half[0]
        corners.append((CORNER_SIGNS * half) @ p.rot.T + p.center)
    stacked = np.concatenate(corners)
    return stacked.min(axis=0), stacked.max(axis=0)


def fit_label(parts: list[Part]) -> tuple[list[Part], np.ndarray]:
    """Parts re-centred in their tight label box, and the box size (l, w, h).

    The box is the parts' extent plus ``MARGIN`` on the sides and the top; its bottom is the
    parts' lowest point (wheels and feet stand on the ground), as a careful annotator draws it.
    """
    low, high = part_extent(parts)
    low = low - np.array([MARGIN, MARGIN, 0.0])
    high = high + MARGIN
    centre = (low + high) / 2
    moved = [
        Part(
            kind=p.kind,
            center=p.center - centre,
            rot=p.rot,
            size=p.size,
            material=p.material,
            color=p.color,
            reflectivity=p.reflectivity,
            part=p.part,
        )
        for p in parts
    ]
    return moved, high - low


PART_BUILDERS: dict[str, Callable[[np.ndarray, np.random.Generator], list[Part]]] = {
    "Car": car_parts,
    "Van": lambda size, rng: car_parts(size, rng, van=True),
    "Truck": lambda size, rng: car_parts(size, rng, van=True),
    "Bus": lambda size, rng: car_parts(size, rng, van=True),
    "Pedestrian": pedestrian_parts,
    "Cyclist": cyclist_parts,
}
