"""KITTI ``label_2`` files → :class:`cod_core.structures.Annotations` in the LiDAR frame.

A label line has 15 columns (16 with a score): type, truncated, occluded, alpha, bbox (4),
dimensions h w l (3), location x y z (3, bottom centre, rectified camera frame), rotation_y.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cod_core.errors import CodInputError
from cod_core.geometry import Calibration, camera_to_lidar_boxes
from cod_core.structures import IGNORE_LABEL, Annotations

DEFAULT_CLASSES = ("Car", "Pedestrian", "Cyclist")


@dataclass(kw_only=True)
class KittiLabelRows:
    """The parsed lines of one label file (M objects; DontCare lines separately)."""

    names: list[str]
    truncation: np.ndarray  # (M,)
    occlusion: np.ndarray  # (M,) int
    alpha: np.ndarray  # (M,)
    boxes2d: np.ndarray  # (M, 4)
    dimensions: np.ndarray  # (M, 3) h, w, l
    location: np.ndarray  # (M, 3)
    rotation_y: np.ndarray  # (M,)
    dontcare: np.ndarray  # (D, 4)


def parse_kitti_label_text(
    text: str, *, source: str | os.PathLike[str] | None = None
) -> KittiLabelRows:
    """Parse the text of a KITTI label file; a malformed line is a :class:`CodInputError`."""
    names: list[str] = []
    values: list[list[float]] = []
    dontcare: list[list[float]] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        if len(fields) not in (15, 16):
            raise CodInputError(
                f"line {number} has {len(fields)} columns, expected 15 (type, truncated, occluded, "
                f"alpha, bbox×4, h w l, x y z, rotation_y) or 16 with a score",
                path=source,
            )
        try:
            numbers = [float(v) for v in fields[1:15]]
        except ValueError:
            raise CodInputError(
                f"line {number} has a non-numeric value: {raw.strip()[:80]!r}", path=source
            ) from None
        if not np.all(np.isfinite(numbers)):
            raise CodInputError(f"line {number} has NaN or infinite values", path=source)
        if fields[0] == "DontCare":
            dontcare.append(numbers[3:7])
            continue
        names.append(fields[0])
        values.append(numbers)
    table = np.asarray(values, dtype=np.float64).reshape(-1, 14)
    return KittiLabelRows(
        names=names,
        truncation=table[:, 0].astype(np.float32),
        occlusion=table[:, 1].astype(np.int64),
        alpha=table[:, 2].astype(np.float32),
        boxes2d=table[:, 3:7].astype(np.float32),
        dimensions=table[:, 7:10],
        location=table[:, 10:13],
        rotation_y=table[:, 13],
        dontcare=np.asarray(dontcare, dtype=np.float32).reshape(-1, 4),
    )


def read_kitti_label(path: str | os.PathLike[str]) -> KittiLabelRows:
    """Read and parse a KITTI label file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CodInputError("label file not found", path=path) from None
    except UnicodeDecodeError:
        raise CodInputError("label file is not UTF-8 text", path=path) from None
    return parse_kitti_label_text(text, source=path)


def class_labels(names: Sequence[str], class_names: Sequence[str]) -> np.ndarray:
    """(M,) int64 index into ``class_names``, :data:`IGNORE_LABEL` for any other type."""
    index = {name: i for i, name in enumerate(class_names)}
    return np.array([index.get(n, IGNORE_LABEL) for n in names], dtype=np.int64)


def annotations_from_rows(
    rows: KittiLabelRows, calib: Calibration, class_names: Sequence[str] = DEFAULT_CLASSES
) -> Annotations:
    """LiDAR-frame :class:`Annotations` from parsed KITTI rows.

    Every object is kept: types in ``class_names`` get their index, all others (Van,
    Person_sitting, Truck, Misc, ...) :data:`IGNORE_LABEL`, so evaluation still sees them.
    """
    boxes3d = camera_to_lidar_boxes(rows.location, rows.dimensions, rows.rotation_y, calib)
    return Annotations(
        boxes3d=np.asarray(boxes3d, np.float32).reshape(-1, 7),
        boxes2d=rows.boxes2d,
        labels=class_labels(rows.names, class_names),
        names=list(rows.names),
        truncation=rows.truncation,
        occlusion=rows.occlusion,
        alpha=rows.alpha,
        dontcare_boxes2d=rows.dontcare,
        class_names=tuple(class_names),
    )
