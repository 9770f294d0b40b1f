"""The KITTI line layout (15 label / 16 result columns), its error type and its value rules.

One set of rules for every reader of KITTI lines (cod-eval's folders, the in-memory
:class:`~cod_eval.kitti_objects.KittiObjects`, cod-datasets' label reader):

- every number is finite *as float32* (|v| <= 3.4e38): the detectors and datasets keep
  float32, so a value like ``1e300`` (finite in float64) would become infinity there;
- box sizes ``h, w, l`` are >= 0, or all three are KITTI's ``-1`` ("not given", DontCare);
- a 2D box is not inverted: ``x1 <= x2`` and ``y1 <= y2`` (checked by the file readers of
  :mod:`cod_eval.kitti_reader`; see :func:`inverted_box_rows` for how the devkit differs).
"""

from __future__ import annotations

import os
from typing import Literal

import numpy as np

__all__ = [
    "COLUMN_NAMES",
    "FLOAT32_MAX",
    "NUM_COLUMNS",
    "FileKind",
    "KittiFormatError",
    "bad_size_rows",
    "describe_value",
    "finite_as_float32",
    "inverted_box_rows",
]

FileKind = Literal["label", "result"]
NUM_COLUMNS: dict[str, int] = {"label": 15, "result": 16}
COLUMN_NAMES = (
    "type",
    "truncated",
    "occluded",
    "alpha",
    "bbox x1",
    "bbox y1",
    "bbox x2",
    "bbox y2",
    "height",
    "width",
    "length",
    "location x",
    "location y",
    "location z",
    "rotation_y",
    "score",
)
FLOAT32_MAX = float(np.finfo(np.float32).max)


class KittiFormatError(ValueError):
    """A KITTI label or result file that cannot be read; the message names file and line.

    Besides the one-line message, a line error carries its parts for callers that word it
    their own way: ``path``, ``line`` (1-based), ``problem`` (the message without the
    location), ``found_columns`` (a wrong column count) and ``bad_token`` (a field that
    is not a number).
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
        found_columns: int | None = None,
        bad_token: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.problem = message
        self.found_columns = found_columns
        self.bad_token = bad_token
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {message}" if self.path is not None else message)

    def __reduce__(self):  # keep the keyword fields through pickling (multiprocessing)
        return _rebuild_error, (
            self.problem,
            self.path,
            self.line,
            self.found_columns,
            self.bad_token,
        )


def _rebuild_error(message, path, line, found_columns, bad_token) -> KittiFormatError:
    return KittiFormatError(
        message, path=path, line=line, found_columns=found_columns, bad_token=bad_token
    )


def finite_as_float32(values: np.ndarray) -> np.ndarray:
    """Elementwise: finite and within float32 range (False for NaN, inf and |v| > 3.4e38)."""
    with np.errstate(invalid="ignore"):
        return np.abs(values) <= FLOAT32_MAX


def bad_size_rows(dimensions: np.ndarray) -> np.ndarray:
    """(N,) bool for ``dimensions`` (N, 3) ``h, w, l``: a negative size other than -1 -1 -1."""
    not_given = (dimensions == -1.0).all(axis=1)
    return (dimensions < 0).any(axis=1) & ~not_given


def inverted_box_rows(bbox: np.ndarray) -> np.ndarray:
    """(N,) bool for ``bbox`` (N, 4) ``x1, y1, x2, y2``: ``x1 > x2`` or ``y1 > y2``.

    Devkit deviation: ``evaluate_object.cpp`` reads such a box and scores it. Its
    ``boxoverlap`` gives an inverted box zero overlap with everything, so an inverted result
    is a false positive on bbox/AOS (its height is taken with ``fabs``); an inverted label
    with ``y2 < y1`` has a negative height, so it is ignored in every difficulty, and one
    with only ``x2 < x1`` counts and can never be matched. Both silently lower the AP, so the
    readers reject the line instead. A degenerate box (``x1 == x2``, e.g. ``-1 -1 -1 -1``
    for "no 2D box") is kept, as in the devkit.
    """
    return (bbox[:, 0] > bbox[:, 2]) | (bbox[:, 1] > bbox[:, 3])


def describe_value(value: float) -> str:
    """A number as a message shows it: ``nan``, ``inf``, ``1e+300`` (never ``np.float64(...)``)."""
    return f"{float(value):g}"
