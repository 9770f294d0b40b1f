"""KITTI ``label_2`` files → :class:`cod_core.structures.Annotations` in the LiDAR frame.

A label line has 15 columns (16 with a score): type, truncated, occluded, alpha, bbox (4),
dimensions h w l (3), location x y z (3, bottom centre, rectified camera frame), rotation_y.

The lines are parsed by cod-eval's KITTI parser (:mod:`cod_eval.kitti_reader`), so the
dataset and the evaluation accept and reject the same lines: a file uses one format (15 or
16 columns, chosen by its first line), every number is finite as float32, sizes are >= 0
or KITTI's ``-1 -1 -1``, and a UTF-8 byte-order mark is dropped. Types are compared
ignoring case, as cod-eval and the devkit (``strcasecmp``) do: ``car`` is a Car, ``dontcare``
a DontCare region, and a KITTI type comes back spelled as KITTI spells it.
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
from cod_eval.kitti_classes import KITTI_TYPES
from cod_eval.kitti_columns import NUM_COLUMNS, KittiFormatError
from cod_eval.kitti_reader import parse_kitti_text, read_text

DEFAULT_CLASSES = ("Car", "Pedestrian", "Cyclist")
_COLUMNS = "type, truncated, occluded, alpha, bbox×4, h w l, x y z, rotation_y"
_KITTI_SPELLING = {name.lower(): name for name in KITTI_TYPES}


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
    source: str | None = None  # the file, for error messages


def _file_kind(text: str) -> str:
    """``result`` when the first non-blank line has 16 columns (a score), else ``label``."""
    for line in text.removeprefix("\ufeff").splitlines():
        fields = line.split()
        if fields:
            return "result" if len(fields) == NUM_COLUMNS["result"] else "label"
    return "label"


def _reworded(err: KittiFormatError, kind: str) -> str:
    """cod-eval's line error in this reader's words (``line N has ...``)."""
    if err.line is None:
        return err.problem
    if err.found_columns is not None:
        if err.found_columns not in NUM_COLUMNS.values():
            return (
                f"line {err.line} has {err.found_columns} columns, expected 15 ({_COLUMNS}) "
                "or 16 with a score"
            )
        return (
            f"line {err.line} has {err.found_columns} columns but the first line has "
            f"{NUM_COLUMNS[kind]}; a label file uses one format"
        )
    if err.bad_token is not None:
        return f"line {err.line} has a non-numeric value: {err.problem}"
    return f"line {err.line}: {err.problem}"


def parse_kitti_label_text(
    text: str, *, source: str | os.PathLike[str] | None = None
) -> KittiLabelRows:
    """Parse the text of a KITTI label file; a malformed line is a :class:`CodInputError`."""
    kind = _file_kind(text)
    try:
        names, values = parse_kitti_text(
            text, path=str(source) if source is not None else "<label text>", kind=kind
        )
    except KittiFormatError as err:
        raise CodInputError(_reworded(err, kind), path=source) from None
    table = values[:, :14]
    names = [_KITTI_SPELLING.get(name.lower(), name) for name in names]
    dontcare = np.array([name == "DontCare" for name in names], dtype=bool).reshape(-1)
    objects = table[~dontcare]
    return KittiLabelRows(
        names=[name for name in names if name != "DontCare"],
        truncation=objects[:, 0].astype(np.float32),
        occlusion=objects[:, 1].astype(np.int64),
        alpha=objects[:, 2].astype(np.float32),
        boxes2d=objects[:, 3:7].astype(np.float32),
        dimensions=objects[:, 7:10],
        location=objects[:, 10:13],
        rotation_y=objects[:, 13],
        dontcare=table[dontcare, 3:7].astype(np.float32).reshape(-1, 4),
        source=None if source is None else str(source),
    )


def read_kitti_label(path: str | os.PathLike[str]) -> KittiLabelRows:
    """Read and parse a KITTI label file (a regular UTF-8 file; see :func:`cod_eval.kitti_reader.read_text`)."""
    path = Path(path)
    try:
        text = read_text(path)
    except KittiFormatError as err:
        problem = "label file not found" if err.problem == "file not found" else err.problem
        raise CodInputError(problem, path=path) from None
    return parse_kitti_label_text(text, source=path)


def class_labels(names: Sequence[str], class_names: Sequence[str]) -> np.ndarray:
    """(M,) int64 index into ``class_names``, :data:`IGNORE_LABEL` for any other type.

    Names match ignoring case (``car`` is ``Car``), as cod-eval matches a class."""
    index: dict[str, int] = {}
    for i, name in enumerate(class_names):
        index.setdefault(name.lower(), i)
    return np.array([index.get(n.lower(), IGNORE_LABEL) for n in names], dtype=np.int64)


def annotations_from_rows(
    rows: KittiLabelRows, calib: Calibration, class_names: Sequence[str] = DEFAULT_CLASSES
) -> Annotations:
    """LiDAR-frame :class:`Annotations` from parsed KITTI rows.

    Every object is kept: types in ``class_names`` get their index, all others (Van,
    Person_sitting, Truck, Misc, ...) :data:`IGNORE_LABEL`, so evaluation still sees them.
    """
    boxes3d = camera_to_lidar_boxes(rows.location, rows.dimensions, rows.rotation_y, calib)
    with np.errstate(over="ignore", invalid="ignore"):
        boxes3d = np.asarray(boxes3d, np.float32).reshape(-1, 7)
    if not np.isfinite(boxes3d).all():
        row = int(np.argmin(np.isfinite(boxes3d).all(axis=1)))
        raise CodInputError(
            f"object {row + 1} ({rows.names[row]}) has a 3D box beyond float32 range in the LiDAR "
            "frame (checked after the cast)",
            path=rows.source,
        )
    return Annotations(
        boxes3d=boxes3d,
        boxes2d=rows.boxes2d,
        labels=class_labels(rows.names, class_names),
        names=list(rows.names),
        truncation=rows.truncation,
        occlusion=rows.occlusion,
        alpha=rows.alpha,
        dontcare_boxes2d=rows.dontcare,
        class_names=tuple(class_names),
    )
