"""Where the labelled objects go: cars in lanes and parked at the kerb, people on the pavements
(some crossing), cyclists at the road edge — without overlapping each other or the street furniture.

Everything here is in road coordinates ``(s, d)``; a placement is ``(name, s, d, z_bottom, yaw, size)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cod_datasets.synthetic.layout import RoadLayout
from cod_datasets.synthetic.objects import sample_size


@dataclass(kw_only=True)
class Placement:
    """One object in road coordinates; ``size`` is (length, width, height)."""

    name: str
    s: float
    d: float
    z_bottom: float
    yaw: float
    size: np.ndarray


@dataclass(frozen=True, kw_only=True)
class PlacementCounts:
    """How many objects of each kind to try to place (inclusive ranges, drawn per frame)."""

    cars: tuple[int, int] = (4, 14)
    parked_fraction: float = 0.4
    van_fraction: float = 0.12
    large_fraction: float = 0.0
    pedestrians: tuple[int, int] = (0, 7)
    crossing_fraction: float = 0.15
    cyclists: tuple[int, int] = (0, 3)
    s_window: tuple[float, float] = (-12.0, 75.0)


def footprint(
    s: float, d: float, yaw: float, length: float, width: float, pad: float = 0.0
) -> np.ndarray:
    """(4, 2) corners of a box footprint in road coordinates."""
    c, si = np.cos(yaw), np.sin(yaw)
    hl, hw = length / 2 + pad, width / 2 + pad
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    return local @ np.array([[c, si], [-si, c]]) + np.array([s, d])


def _axes(polys: np.ndarray) -> np.ndarray:
    """(..., 4, 2) edge normals of quadrilaterals (..., 4, 2)."""
    edges = np.roll(polys, -1, axis=-2) - polys
    return np.stack([-edges[..., 1], edges[..., 0]], axis=-1)


class _Occupancy:
    """Footprints taken so far; a new one is added only if it overlaps none (separating axes,
    tested against all of them at once)."""

    def __init__(self, blocked: list[np.ndarray]) -> None:
        self.polys = np.asarray(blocked, np.float64).reshape(-1, 4, 2)
        self.axes = _axes(self.polys)

    def try_add(self, poly: np.ndarray) -> bool:
        if len(self.polys):
            axes = np.concatenate(
                [np.broadcast_to(_axes(poly), self.axes.shape), self.axes], axis=1
            )  # (B, 8, 2)
            pa = np.einsum("kj,baj->bak", poly, axes)  # (B, 8, 4)
            pb = np.einsum("bkj,baj->bak", self.polys, axes)
            separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
            if not separated.any(axis=1).all():
                return False
        self.polys = np.concatenate([self.polys, poly[None]])
        self.axes = np.concatenate([self.axes, _axes(poly)[None]])
        return True


def place_objects(
    layout: RoadLayout,
    counts: PlacementCounts,
    rng: np.random.Generator,
    *,
    keep_out: list[np.ndarray],
    large_names: tuple[str, ...] = (),
) -> list[Placement]:
    """Draw the objects of one scene. ``keep_out``: footprints already taken (ego vehicle, trees)."""
    occ = _Occupancy(keep_out)
    out: list[Placement] = []
    s_lo, s_hi = counts.s_window
    kerb = layout.kerb_height

    def attempt(name: str, s: float, d: float, z: float, yaw: float, size: np.ndarray) -> None:
        if occ.try_add(footprint(s, d, yaw, size[0], size[1], pad=0.25)):
            out.append(Placement(name=name, s=s, d=d, z_bottom=z, yaw=yaw, size=size))

    n_cars = int(rng.integers(counts.cars[0], counts.cars[1] + 1))
    for _ in range(n_cars):
        r = rng.random()
        if large_names and r < counts.large_fraction:
            name = str(rng.choice(large_names))
        elif r < counts.large_fraction + counts.van_fraction:
            name = "Van"
        else:
            name = "Car"
        size = sample_size(name, rng)
        s = float(rng.uniform(s_lo, s_hi))
        if layout.cross_s is not None and rng.random() < 0.25:
            # On the crossing road, driving across the view.
            d = float(rng.uniform(-layout.half_width - 25, layout.half_width + 25))
            lane = float(rng.choice([-1.0, 1.0])) * layout.cross_half_width / 2
            yaw = np.pi / 2 if lane > 0 else -np.pi / 2
            attempt(name, layout.cross_s + lane, d, 0.0, yaw + rng.normal(0, 0.05), size)
            continue
        if rng.random() < counts.parked_fraction:
            side = float(rng.choice([-1.0, 1.0]))
            d = side * (layout.half_width - size[1] / 2 - float(rng.uniform(0.15, 0.5)))
            yaw = (
                (0.0 if side < 0 else np.pi) if rng.random() < 0.8 else (np.pi if side < 0 else 0.0)
            )
            attempt(name, s, d, 0.0, yaw + rng.normal(0, 0.04), size)
            continue
        lane_d = float(rng.choice(layout.lane_centers))
        yaw = 0.0 if lane_d < 0 else np.pi
        attempt(name, s, lane_d + rng.normal(0, 0.25), 0.0, yaw + rng.normal(0, 0.04), size)

    for _ in range(int(rng.integers(counts.pedestrians[0], counts.pedestrians[1] + 1))):
        size = sample_size("Pedestrian", rng)
        s = float(rng.uniform(max(s_lo, 2.0), s_hi * 0.7))
        if rng.random() < counts.crossing_fraction:
            d = float(rng.uniform(-layout.half_width, layout.half_width))
            yaw = float(rng.choice([np.pi / 2, -np.pi / 2])) + rng.normal(0, 0.2)
            attempt("Pedestrian", s, d, 0.0, yaw, size)
            continue
        side = float(rng.choice([-1.0, 1.0]))
        pw = layout.pavement_width[0 if side > 0 else 1]
        d = side * (layout.half_width + float(rng.uniform(0.5, max(pw - 0.5, 0.6))))
        yaw = (
            float(rng.choice([0.0, np.pi])) + rng.normal(0, 0.3)
            if rng.random() < 0.75
            else float(rng.uniform(-np.pi, np.pi))
        )
        attempt("Pedestrian", s, d, kerb, yaw, size)
        if rng.random() < 0.25:  # a companion walking alongside
            size2 = sample_size("Pedestrian", rng)
            attempt(
                "Pedestrian",
                s + rng.normal(0, 0.3),
                d - side * 0.75,
                kerb,
                yaw + rng.normal(0, 0.1),
                size2,
            )

    for _ in range(int(rng.integers(counts.cyclists[0], counts.cyclists[1] + 1))):
        size = sample_size("Cyclist", rng)
        s = float(rng.uniform(max(s_lo, 3.0), s_hi * 0.8))
        side = float(rng.choice([-1.0, 1.0], p=[0.65, 0.35]))
        d = side * (layout.half_width - float(rng.uniform(0.6, 1.4)))
        yaw = (0.0 if side < 0 else np.pi) + rng.normal(0, 0.08)
        attempt("Cyclist", s, d, 0.0, yaw, size)
    return out
