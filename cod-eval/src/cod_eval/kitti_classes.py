"""The constants of the KITTI object protocol: classes, difficulties and minimum overlaps.

Values from the official devkit (``evaluate_object.cpp``): ``MIN_HEIGHT``,
``MAX_OCCLUSION``, ``MAX_TRUNCATION`` and the minimum overlaps for Car, Pedestrian and
Cyclist. The devkit has no minimum overlap for Van, Truck and Person_sitting; for those
the values of the widespread Python port (``kitti_object_eval_python``) are used.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

__all__ = [
    "DAIR_V2X_TYPES",
    "DEFAULT_CLASSES",
    "DIFFICULTIES",
    "KITTI_TYPES",
    "MAX_OCCLUSION",
    "MAX_TRUNCATION",
    "METRICS",
    "MIN_HEIGHT",
    "NEIGHBOUR_CLASSES",
    "SUPPORTED_CLASSES",
    "min_overlap",
    "normalize_class",
    "normalize_classes",
]

Metric = Literal["bbox", "bev", "3d", "aos"]
Overlaps = Literal["strict", "loose"]

DIFFICULTIES: tuple[str, ...] = ("easy", "moderate", "hard")
MIN_HEIGHT: tuple[int, ...] = (40, 25, 25)  # pixels; ground truth needs height > this
MAX_OCCLUSION: tuple[int, ...] = (0, 1, 2)
MAX_TRUNCATION: tuple[float, ...] = (0.15, 0.3, 0.5)

METRICS: tuple[str, ...] = ("bbox", "bev", "3d", "aos")
DEFAULT_CLASSES: tuple[str, ...] = ("Car", "Pedestrian", "Cyclist")
SUPPORTED_CLASSES: tuple[str, ...] = (
    "Car",
    "Pedestrian",
    "Cyclist",
    "Van",
    "Truck",
    "Person_sitting",
)
# every object type of the KITTI label format (devkit_object's readme.txt); the devkit
# compares types with strcasecmp, so "car" is Car. A type outside this list matches no class
# and is reported by the folder loader (cod_eval.kitti_dirs), not dropped silently.
KITTI_TYPES: tuple[str, ...] = (
    "Car",
    "Van",
    "Truck",
    "Pedestrian",
    "Person_sitting",
    "Cyclist",
    "Tram",
    "Misc",
    "DontCare",
)
# the object types of DAIR-V2X-I labels that are no KITTI type (its readers write them into
# KITTI-format label files): not evaluated, as any type outside KITTI_TYPES, but expected, so
# the folder loader does not report them as it reports a type it does not know (a typo)
DAIR_V2X_TYPES: tuple[str, ...] = ("Bus", "Tricyclist", "Motorcyclist", "Barrowlist", "Trafficcone")
# ground truth of the neighbour class is neither rewarded nor punished (devkit cleanData)
NEIGHBOUR_CLASSES: dict[str, str] = {"Car": "Van", "Pedestrian": "Person_sitting"}

# minimum overlap for (bbox, bev, 3d); aos uses the bbox overlap
_STRICT: dict[str, tuple[float, float, float]] = {
    "Car": (0.7, 0.7, 0.7),
    "Pedestrian": (0.5, 0.5, 0.5),
    "Cyclist": (0.5, 0.5, 0.5),
    "Van": (0.7, 0.7, 0.7),
    "Truck": (0.7, 0.7, 0.7),
    "Person_sitting": (0.5, 0.5, 0.5),
}
_LOOSE: dict[str, tuple[float, float, float]] = {
    "Car": (0.7, 0.5, 0.5),
    "Pedestrian": (0.5, 0.25, 0.25),
    "Cyclist": (0.5, 0.25, 0.25),
    "Van": (0.7, 0.5, 0.5),
    "Truck": (0.5, 0.5, 0.5),
    "Person_sitting": (0.5, 0.25, 0.25),
}
_METRIC_INDEX = {"bbox": 0, "aos": 0, "bev": 1, "3d": 2}


def normalize_class(name: str) -> str:
    """The canonical spelling of a supported class name (case-insensitive), or ValueError."""
    for known in SUPPORTED_CLASSES:
        if known.lower() == name.strip().lower():
            return known
    raise ValueError(f"unknown class {name!r}; supported: {', '.join(SUPPORTED_CLASSES)}")


def normalize_classes(names: Sequence[str]) -> tuple[str, ...]:
    """Canonical spellings of ``names``; ValueError for an unknown class or one given twice
    (it would weigh twice in the mean AP)."""
    if isinstance(names, str):
        names = (names,)
    out: list[str] = []
    for name in names:
        canonical = normalize_class(name)
        if canonical in out:
            raise ValueError(f"class {canonical} is given twice; list each class once")
        out.append(canonical)
    return tuple(out)


def min_overlap(class_name: str, metric: str, overlaps: str = "strict") -> float:
    """Minimum overlap of ``class_name`` for ``metric`` under ``strict`` or ``loose``."""
    if overlaps not in ("strict", "loose"):
        raise ValueError(f"unknown overlaps {overlaps!r}; use 'strict' or 'loose'")
    if metric not in _METRIC_INDEX:
        raise ValueError(f"unknown metric {metric!r}; use one of {', '.join(METRICS)}")
    table = _STRICT if overlaps == "strict" else _LOOSE
    return table[normalize_class(class_name)][_METRIC_INDEX[metric]]
