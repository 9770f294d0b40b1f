"""Writing KITTI label and result files: the one writer of KITTI lines in COD.

:func:`format_kitti_lines` writes 15 columns per object for ground truth (no scores) and 16
for results; :func:`write_kitti_file` writes them atomically. What it writes,
:mod:`cod_eval.kitti_reader` reads back (the same value rules apply on both sides).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cod_eval.atomic import write_text_atomic
from cod_eval.kitti_columns import FLOAT32_MAX
from cod_eval.kitti_objects import KittiObjects

__all__ = ["format_kitti_lines", "write_kitti_file"]


def _number(value: float, decimals: int | None) -> str:
    value = float(value)
    if not abs(value) <= FLOAT32_MAX:
        raise ValueError(f"cannot write {value:g} in KITTI format (not a finite float32 number)")
    if decimals is None:
        return repr(value)  # the shortest text that reads back to the same float64
    return f"{value:.{decimals}f}"


def format_kitti_lines(objects: KittiObjects, *, exact: bool = False) -> str:
    """KITTI text for ``objects``: 16 columns when it has scores, else 15 (label format).

    By default geometry, truncation and alpha are written with two decimals as in KITTI
    and scores with four. ``exact=True`` writes every number as the shortest text that
    reads back to the same float64, so evaluating the file equals evaluating ``objects``.
    """
    geometry, score_digits = (None, None) if exact else (2, 4)
    columns = np.concatenate(
        [
            objects.truncation[:, None],
            objects.alpha[:, None],
            objects.bbox,
            objects.dimensions,
            objects.location,
            objects.rotation_y[:, None],
        ],
        axis=1,
    )
    lines = []
    for i in range(len(objects)):
        name = str(objects.names[i])
        if len(name.split()) != 1 or name != name.strip():
            raise ValueError(f"cannot write class name {name!r} in KITTI format (one word)")
        fields = [_number(v, geometry) for v in columns[i]]
        fields.insert(1, str(int(objects.occlusion[i])))
        if objects.score is not None:
            fields.append(_number(objects.score[i], score_digits))
        lines.append(f"{name} " + " ".join(fields))
    return "".join(line + "\n" for line in lines)


def write_kitti_file(
    path: str | os.PathLike[str], objects: KittiObjects, *, exact: bool = False
) -> Path:
    """Write ``objects`` as a KITTI label (no scores) or result (with scores) file, atomically."""
    return write_text_atomic(path, format_kitti_lines(objects, exact=exact))
