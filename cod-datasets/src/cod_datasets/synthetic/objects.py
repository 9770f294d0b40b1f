"""Labelled objects of the synthetic scenes: class-typical sizes, the parts they are built of, and
their label boxes.

An object's label is a LiDAR-frame box ``(x, y, z, dx, dy, dz, yaw)``. Its parts are built from a
size drawn from the class statistics (``vehicles``, ``people``, ``cyclists``), then the box is
fitted tightly around them (:func:`fit_label`): the box *is* the parts' extent, so the label's
size follows the geometry and the projected box lies on the rendered pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cod_datasets.synthetic.cyclists import cyclist_parts
from cod_datasets.synthetic.parts import Part, part_extent
from cod_datasets.synthetic.people import pedestrian_parts
from cod_datasets.synthetic.vehicles import car_parts

#: Clearance between the parts and the label box on the sides and the top (metres), so range
#: noise (σ = 1.2 cm) rarely pushes an object's LiDAR points out of its box; the bottom touches
#: the ground. Vehicles have whole faces on their box, people only toes, hands and luggage.
MARGIN = {"Pedestrian": 0.01, "Cyclist": 0.01}
VEHICLE_MARGIN = 0.02

#: (mean, std) of (length, width, height) in metres per class; KITTI training-set statistics.
CLASS_SIZES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "Car": ((3.88, 1.63, 1.53), (0.30, 0.08, 0.10)),
    "Van": ((5.08, 1.90, 2.21), (0.35, 0.09, 0.18)),
    "Truck": ((9.5, 2.5, 3.3), (1.5, 0.12, 0.3)),
    "Bus": ((11.0, 2.6, 3.2), (0.8, 0.08, 0.15)),
    "Pedestrian": ((0.80, 0.60, 1.73), (0.12, 0.06, 0.08)),
    "Cyclist": ((1.76, 0.60, 1.73), (0.10, 0.05, 0.07)),
}

PART_BUILDERS: dict[str, Callable[[np.ndarray, np.random.Generator], list[Part]]] = {
    "Car": car_parts,
    "Van": lambda size, rng: car_parts(size, rng, van=True),
    "Truck": lambda size, rng: car_parts(size, rng, van=True),
    "Bus": lambda size, rng: car_parts(size, rng, van=True),
    "Pedestrian": pedestrian_parts,
    "Cyclist": cyclist_parts,
}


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


def margin(name: str) -> float:
    """The label box's clearance around the parts of class ``name`` (see :data:`MARGIN`)."""
    return MARGIN.get(name, VEHICLE_MARGIN)


def build_parts(name: str, size: np.ndarray, rng: np.random.Generator) -> list[Part]:
    """The parts of an object of class ``name`` whose label box will be about ``size``."""
    inner = np.asarray(size, float) - np.array([2.0, 2.0, 1.0]) * margin(name)
    return PART_BUILDERS[name](inner, rng)


def fit_label(parts: list[Part], clearance: float) -> tuple[list[Part], np.ndarray]:
    """Parts re-centred in their tight label box, and the box size (l, w, h).

    The box is the parts' extent plus ``clearance`` on the sides and the top; its bottom is the
    parts' lowest point (wheels and feet stand on the ground), as a careful annotator draws it.
    """
    low, high = part_extent(parts)
    low = low - np.array([clearance, clearance, 0.0])
    high = high + clearance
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
