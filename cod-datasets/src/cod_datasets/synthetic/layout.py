"""Street layout of a synthetic scene: road, markings, pavements with kerbs, buildings, trees, poles.

Layout is built in road coordinates ``(s, d, z)``: ``s`` along the road, ``d`` to its left, ``z``
up from the road surface. :class:`RoadFrame` maps them to the rig frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

from cod_datasets.synthetic.near_field import NearField
from cod_datasets.synthetic.primitives import (
    BOX,
    CYLINDER,
    ELLIPSOID,
    Material,
    PrimitiveSet,
    rotation_z,
)


@dataclass(frozen=True, kw_only=True)
class RoadFrame:
    """Road coordinates → rig frame: ``xy = R(psi) @ (s, d) + offset``, ``z = z_road + ground_z``."""

    psi: float
    offset: np.ndarray
    ground_z: float

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation of the street's axes in the rig frame (the one its boxes carry)."""
        return rotation_z(self.psi)

    def to_rig(self, s: np.ndarray, d: np.ndarray, z: np.ndarray | float = 0.0) -> np.ndarray:
        c, si = float(np.cos(self.psi)), float(np.sin(self.psi))
        x = c * s - si * d + float(self.offset[0])
        y = si * s + c * d + float(self.offset[1])
        return np.stack(np.broadcast_arrays(x, y, np.asarray(z) + self.ground_z), axis=-1)

    def to_road(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates of rig-frame points (float32 in, float32 out)."""
        c, si = float(np.cos(self.psi)), float(np.sin(self.psi))
        dx, dy = x - float(self.offset[0]), y - float(self.offset[1])
        return c * dx + si * dy, c * dy - si * dx


@dataclass(kw_only=True)
class RoadLayout:
    """Where the road, its lines and the pavements are (road coordinates, metres).

    Attributes:
        half_width: half the carriageway width.
        lane_width: width of a lane.
        lanes: number of lanes (lines between them at ``-half_width + k * lane_width``).
        markings: whether lane lines are painted.
        pavement_width: (left, right) pavement widths.
        kerb_height: pavement height above the road.
        cross_s: ``s`` of a crossing road's centre line, or None.
        cross_half_width: its half width.
        verge: ground material beyond the pavements, per side (left, right).
        s_range: extent of the modelled street along ``s``.
    """

    half_width: float
    lane_width: float
    lanes: int
    markings: bool
    pavement_width: tuple[float, float]
    kerb_height: float
    cross_s: float | None
    cross_half_width: float
    verge: tuple[int, int]
    s_range: tuple[float, float]
    lane_centers: list[float] = field(default_factory=list)

    def on_cross_road(self, s: np.ndarray) -> np.ndarray:
        if self.cross_s is None:
            return np.zeros(np.shape(s), bool)
        return np.abs(s - self.cross_s) <= self.cross_half_width

    def ground_material(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Material of the ground at road coordinates (the pavement tops are boxes, not ground)."""
        road = (np.abs(d) <= self.half_width) | self.on_cross_road(s)
        mat = np.where(d > 0, self.verge[0], self.verge[1]).astype(np.int16)
        mat[road] = Material.ASPHALT
        if self.markings:
            on_main = (np.abs(d) <= self.half_width) & ~self.on_cross_road(s)
            line = np.zeros(np.shape(s), bool)
            for k in range(1, self.lanes):
                dl = -self.half_width + k * self.lane_width
                dashed = (k != self.lanes // 2) or self.lanes > 2
                near = np.abs(d - dl) < 0.07
                line |= near & ((np.mod(s, 12.0) < 3.0) if dashed else True)
            for edge in (self.half_width - 0.3, -self.half_width + 0.3):
                line |= np.abs(d - edge) < 0.08
            mat[line & on_main] = Material.MARKING
        return mat


def _segments(
    s0: float, s1: float, rng: np.random.Generator, lo: float, hi: float
) -> list[tuple[float, float]]:
    out, s = [], s0
    while s < s1:
        length = float(rng.uniform(lo, hi))
        out.append((s, min(s + length, s1)))
        s += length
    return out


def _add_box(
    prims: PrimitiveSet, frame: RoadFrame, s, d, z, half, yaw, material, color, refl
) -> None:
    centre = frame.to_rig(np.asarray(s), np.asarray(d), z)
    prims.add(
        kind=BOX,
        center=centre,
        rot=rotation_z(frame.psi + yaw),
        size=half,
        material=material,
        color=color,
        reflectivity=refl,
    )


_FACADES = np.array(
    [
        [0.82, 0.78, 0.7],
        [0.75, 0.55, 0.42],
        [0.6, 0.6, 0.58],
        [0.88, 0.86, 0.8],
        [0.55, 0.35, 0.28],
        [0.7, 0.68, 0.6],
        [0.85, 0.72, 0.55],
        [0.45, 0.46, 0.5],
    ]
)


def sample_layout(
    rng: np.random.Generator, *, cross_prob: float, s_range: tuple[float, float]
) -> RoadLayout:
    """Draw a street: 2–4 lanes, optional markings, pavements and kerbs, maybe a crossing road."""
    lanes = int(rng.choice([2, 2, 3, 4]))
    lane_width = float(rng.uniform(2.9, 3.6))
    half = lanes * lane_width / 2
    cross = float(rng.uniform(18.0, 55.0)) if rng.random() < cross_prob else None
    verge_choices = [Material.GRASS, Material.PAVEMENT, Material.GRASS]
    layout = RoadLayout(
        half_width=half,
        lane_width=lane_width,
        lanes=lanes,
        markings=bool(rng.random() < 0.7),
        pavement_width=(float(rng.uniform(1.8, 4.0)), float(rng.uniform(1.8, 4.0))),
        kerb_height=float(rng.uniform(0.1, 0.16)),
        cross_s=cross,
        cross_half_width=float(rng.uniform(3.0, 5.0)),
        verge=(int(rng.choice(verge_choices)), int(rng.choice(verge_choices))),
        s_range=s_range,
    )
    layout.lane_centers = [-half + (k + 0.5) * lane_width for k in range(lanes)]
    return layout


#: Distances from the sensor (along the street) where long pavements are cut into pieces:
#: short pieces near the sensors, long ones far away, so each piece's window of rays is tight.
_CUTS = np.array([0.0, 4.0, 8.0, 13.0, 19.0, 27.0, 38.0, 53.0, 75.0, 105.0, 150.0, 210.0])


def _split_near(pieces: list[tuple[float, float]], s_sensor: float) -> list[tuple[float, float]]:
    """``pieces`` (s ranges of at least 1 m) cut at :data:`_CUTS` around ``s_sensor``."""
    cuts = np.concatenate([s_sensor - _CUTS[1:], s_sensor + _CUTS])
    out = []
    for a, b in pieces:
        if b - a < 1.0:
            continue
        inner = np.sort(cuts[(cuts > a + 0.5) & (cuts < b - 0.5)])
        bounds = [a, *inner.tolist(), b]
        out += list(pairwise(bounds))
    return out


def add_background(
    prims: PrimitiveSet,
    layout: RoadLayout,
    frame: RoadFrame,
    rng: np.random.Generator,
    *,
    near_field: NearField | None = None,
) -> list[np.ndarray]:
    """Pavements, buildings, hedges, trees and poles along both sides of the street.

    With ``near_field``, a building, hedge, wall, tree or pole that would reach into it is left
    out (a gap in the row; the random draws are the same as without it). Without (the KITTI
    rig), nothing changes.

    Returns the BEV footprints (4, 2) in road coordinates of everything solid placed on the
    pavements (trees, poles), so objects are not placed through them.
    """

    def keep_clear(start: int) -> bool:
        """Drop the primitives added from ``start`` on when they reach into the near field."""
        if near_field is not None and near_field.touches_any(prims, start):
            prims.truncate(start)
            return False
        return True

    s0, s1 = layout.s_range
    footprints: list[np.ndarray] = []
    pieces = [(s0, s1)]
    if layout.cross_s is not None:
        c, hw = layout.cross_s, layout.cross_half_width
        pieces = [(s0, c - hw), (c + hw, s1)]
    for side, sign in ((0, 1.0), (1, -1.0)):
        pw = layout.pavement_width[side]
        d_mid = sign * (layout.half_width + pw / 2)
        shade = float(rng.uniform(0.55, 0.75))
        for a, b in _split_near(pieces, float(frame.to_road(0.0, 0.0)[0])):
            _add_box(
                prims,
                frame,
                (a + b) / 2,
                d_mid,
                layout.kerb_height / 2,
                ((b - a) / 2, pw / 2, layout.kerb_height / 2),
                0.0,
                Material.PAVEMENT,
                (shade, shade, shade * 0.97),
                0.25,
            )
        # Building row (or a hedge / wall) behind the pavement.
        d_front = layout.half_width + pw + float(rng.uniform(0.0, 4.0))
        facade = _FACADES[rng.integers(len(_FACADES))]
        for a, b in pieces:
            for seg_a, seg_b in _segments(a, b, rng, 7.0, 22.0):
                kind = rng.random()
                length = seg_b - seg_a
                if kind < 0.62:
                    depth = float(rng.uniform(8.0, 14.0))
                    height = float(rng.uniform(4.5, 14.0))
                    gap = float(rng.uniform(0.0, 1.5))
                    setback = float(rng.uniform(0.0, 2.5))
                    color = np.clip(
                        facade * rng.uniform(0.85, 1.1) + rng.uniform(-0.05, 0.05, 3), 0, 1
                    )
                    if rng.random() < 0.5:
                        facade = _FACADES[rng.integers(len(_FACADES))]
                    d_c = sign * (d_front + setback + depth / 2)
                    start = len(prims)
                    _add_box(
                        prims,
                        frame,
                        (seg_a + seg_b) / 2,
                        d_c,
                        height / 2,
                        (max(length - gap, 1.0) / 2, depth / 2, height / 2),
                        0.0,
                        Material.FACADE,
                        color,
                        float(rng.uniform(0.2, 0.4)),
                    )
                    keep_clear(start)
                elif kind < 0.82:
                    height = float(rng.uniform(0.8, 2.2))
                    thick = float(rng.uniform(0.6, 1.2))
                    material = Material.FOLIAGE if rng.random() < 0.6 else Material.WALL
                    color = (
                        np.array([0.2, 0.32, 0.14]) * rng.uniform(0.7, 1.2)
                        if material == Material.FOLIAGE
                        else np.array([0.55, 0.52, 0.48]) * rng.uniform(0.7, 1.1)
                    )
                    start = len(prims)
                    _add_box(
                        prims,
                        frame,
                        (seg_a + seg_b) / 2,
                        sign * (d_front + thick / 2),
                        height / 2,
                        (length / 2, thick / 2, height / 2),
                        0.0,
                        material,
                        np.clip(color, 0, 1),
                        0.2,
                    )
                    keep_clear(start)
                # else: an open gap (lawn or yard) — ground only.
        # Trees and poles on the pavement's outer edge.
        d_row = sign * (layout.half_width + pw - 0.5)
        s = s0 + float(rng.uniform(0, 10))
        spacing = float(rng.uniform(9.0, 20.0))
        while s < s1:
            if (
                not layout.on_cross_road(np.array(s))
                and abs(s - (layout.cross_s or 1e9)) > layout.cross_half_width + 2
            ):
                r = rng.random()
                start = len(prims)
                if r < 0.45:
                    placed = _tree(prims, frame, s, d_row, layout.kerb_height, rng)
                elif r < 0.7:
                    placed = _pole(prims, frame, s, d_row, layout.kerb_height, rng)
                else:
                    placed = None
                if placed is not None and keep_clear(start):
                    footprints.append(placed)
            s += spacing * float(rng.uniform(0.6, 1.4))
    return footprints


def _square(s: float, d: float, r: float) -> np.ndarray:
    return np.array([[s - r, d - r], [s + r, d - r], [s + r, d + r], [s - r, d + r]])


def _tree(
    prims: PrimitiveSet, frame: RoadFrame, s: float, d: float, base: float, rng: np.random.Generator
) -> np.ndarray:
    trunk_r = float(rng.uniform(0.1, 0.2))
    trunk_h = float(rng.uniform(2.0, 3.2))
    bark = np.array([0.3, 0.22, 0.15]) * rng.uniform(0.7, 1.2)
    prims.add(
        kind=CYLINDER,
        center=frame.to_rig(np.asarray(s), np.asarray(d), base + trunk_h / 2),
        rot=np.eye(3),
        size=(trunk_r, 0.0, trunk_h / 2),
        material=Material.TRUNK,
        color=np.clip(bark, 0, 1),
        reflectivity=0.25,
    )
    radius = float(rng.uniform(1.3, 2.8))
    leaf = np.array([0.18, 0.3, 0.1]) * rng.uniform(0.7, 1.3) + rng.uniform(-0.03, 0.03, 3)
    prims.add(
        kind=ELLIPSOID,
        center=frame.to_rig(np.asarray(s), np.asarray(d), base + trunk_h + radius * 0.8),
        rot=rotation_z(float(rng.uniform(0, np.pi))),
        size=(radius, radius * float(rng.uniform(0.8, 1.0)), radius * float(rng.uniform(0.9, 1.3))),
        material=Material.FOLIAGE,
        color=np.clip(leaf, 0, 1),
        reflectivity=0.18,
    )
    return _square(s, d, trunk_r + 0.3)


def _pole(
    prims: PrimitiveSet, frame: RoadFrame, s: float, d: float, base: float, rng: np.random.Generator
) -> np.ndarray:
    lamp = rng.random() < 0.6
    radius = 0.09 if lamp else 0.04
    height = float(rng.uniform(6.0, 8.5)) if lamp else float(rng.uniform(2.3, 3.0))
    grey = float(rng.uniform(0.35, 0.6))
    prims.add(
        kind=CYLINDER,
        center=frame.to_rig(np.asarray(s), np.asarray(d), base + height / 2),
        rot=np.eye(3),
        size=(radius, 0.0, height / 2),
        material=Material.POLE,
        color=(grey, grey, grey * 1.02),
        reflectivity=0.45,
    )
    if not lamp:
        sign_color = [(0.1, 0.3, 0.7), (0.8, 0.1, 0.1), (0.95, 0.95, 0.95), (0.9, 0.75, 0.1)][
            rng.integers(4)
        ]
        _add_box(
            prims,
            frame,
            s,
            d,
            base + height - 0.3,
            (0.03, 0.3, 0.3),
            0.0,
            Material.SIGN,
            sign_color,
            0.9,
        )
    else:
        direction = -np.sign(d)
        _add_box(
            prims,
            frame,
            s,
            d + direction * 0.8,
            base + height,
            (0.25, 0.9, 0.06),
            0.0,
            Material.POLE,
            (grey, grey, grey),
            0.45,
        )
    return _square(s, d, radius + 0.3)
