"""KITTI object files: one frame's objects in memory, and parsing of label and result files.

A KITTI line holds, in order (all in the rectified camera frame of the left colour camera):

====  ==============  ====================================================================
col   field           meaning
====  ==============  ====================================================================
1     type            class name (``Car``, ``Pedestrian``, ..., ``DontCare``)
2     truncated       0..1 (labels; result files carry -1)
3     occluded        0, 1, 2, 3 (labels; result files carry -1)
4     alpha           observation angle, radians; -10 means "not given"
5-8   bbox            x1, y1, x2, y2 in pixels of the original image
9-11  dimensions      height, width, length in metres; -1 means "not given"
12-14 location        x, y, z of the bottom centre, metres (y points down); -1000 "not given"
15    rotation_y      yaw about the camera y axis, radians; -10 "not given"
16    score           result files only: detection confidence
====  ==============  ====================================================================

Label files have exactly 15 columns and result files exactly 16. An empty file is a frame
without objects. A malformed line raises :class:`KittiFormatError` naming file and line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

__all__ = [
    "KittiFormatError",
    "KittiObjects",
    "format_kitti_lines",
    "parse_kitti_files",
    "parse_kitti_text",
    "read_kitti_file",
]

FileKind = Literal["label", "result"]
_NUM_COLUMNS: dict[str, int] = {"label": 15, "result": 16}
_COLUMN_NAMES = (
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


class KittiFormatError(ValueError):
    """A KITTI label or result file that cannot be read; the message names file and line."""


@dataclass(kw_only=True, eq=False)
class KittiObjects:
    """The objects of one frame, as read from one KITTI label or result file.

    Arrays (N = number of objects, all float64 unless said otherwise):

    - ``names`` (N,) str: class names as written in the file.
    - ``truncation`` (N,), ``occlusion`` (N,) int64: as in the label. Result frames may
      leave them out (None): they become -1 as in KITTI result files.
    - ``alpha`` (N,): observation angle, radians.
    - ``bbox`` (N, 4): ``x1, y1, x2, y2`` in original-image pixels.
    - ``dimensions`` (N, 3): ``h, w, l`` in metres.
    - ``location`` (N, 3): bottom centre ``x, y, z`` in the rectified camera frame, metres.
    - ``rotation_y`` (N,): yaw about the camera y axis, radians.
    - ``score`` (N,) or None: detection confidence (None for ground truth).
    """

    frame_id: str
    names: np.ndarray
    truncation: np.ndarray | None = None
    occlusion: np.ndarray | None = None
    alpha: np.ndarray
    bbox: np.ndarray
    dimensions: np.ndarray
    location: np.ndarray
    rotation_y: np.ndarray
    score: np.ndarray | None = None
    source: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.names = np.asarray(self.names, dtype=str).reshape(-1)
        n = self.names.shape[0]
        for name in ("truncation", "occlusion"):
            if getattr(self, name) is None:
                if self.score is None:
                    raise ValueError(
                        f"frame {self.frame_id!r}: ground truth (no score) needs {name}"
                    )
                setattr(self, name, np.full(n, -1))
        shapes = {
            "truncation": (n,),
            "occlusion": (n,),
            "alpha": (n,),
            "bbox": (n, 4),
            "dimensions": (n, 3),
            "location": (n, 3),
            "rotation_y": (n,),
        }
        for name, shape in shapes.items():
            dtype = np.int64 if name == "occlusion" else np.float64
            value = np.asarray(getattr(self, name), dtype=dtype)
            if value.size == 0 and n == 0:
                value = value.reshape(shape)
            if value.shape != shape:
                raise ValueError(
                    f"frame {self.frame_id!r}: {name} has shape {value.shape}, expected {shape}"
                )
            if dtype is np.float64 and not np.isfinite(value).all():
                raise ValueError(f"frame {self.frame_id!r}: {name} contains NaN or infinity")
            setattr(self, name, value)
        dims = self.dimensions
        if ((dims < 0).any(axis=1) & ~(dims == -1.0).all(axis=1)).any():
            raise ValueError(
                f"frame {self.frame_id!r}: negative box size (sizes must be >= 0, or -1 -1 -1)"
            )
        if self.score is not None:
            score = np.asarray(self.score, dtype=np.float64).reshape(-1)
            if score.shape != (n,):
                raise ValueError(
                    f"frame {self.frame_id!r}: score has shape {score.shape}, expected ({n},)"
                )
            if not np.isfinite(score).all():
                raise ValueError(f"frame {self.frame_id!r}: score contains NaN or infinity")
            self.score = score

    def __len__(self) -> int:
        return int(self.names.shape[0])

    @classmethod
    def from_columns(
        cls,
        frame_id: str,
        names: np.ndarray,
        values: np.ndarray,
        *,
        kind: FileKind,
        source: str | None = None,
    ) -> KittiObjects:
        """Objects from parsed columns: ``names`` (N,) str and ``values`` (N, C - 1) float64
        as returned by :func:`parse_kitti_text` (already validated, so no checks here)."""
        obj = cls.__new__(cls)
        obj.frame_id = frame_id
        obj.names = names
        obj.truncation = values[:, 0]
        obj.occlusion = values[:, 1].astype(np.int64)
        obj.alpha = values[:, 2]
        obj.bbox = values[:, 3:7]
        obj.dimensions = values[:, 7:10]
        obj.location = values[:, 10:13]
        obj.rotation_y = values[:, 13]
        obj.score = values[:, 14] if kind == "result" else None
        obj.source = source
        return obj

    @classmethod
    def empty(cls, frame_id: str, *, with_score: bool = False) -> KittiObjects:
        """A frame without objects (``with_score`` for a result frame)."""
        return cls(
            frame_id=frame_id,
            names=np.zeros((0,), dtype=str),
            truncation=np.zeros((0,)),
            occlusion=np.zeros((0,), dtype=np.int64),
            alpha=np.zeros((0,)),
            bbox=np.zeros((0, 4)),
            dimensions=np.zeros((0, 3)),
            location=np.zeros((0, 3)),
            rotation_y=np.zeros((0,)),
            score=np.zeros((0,)) if with_score else None,
        )

    @property
    def boxes3d_camera(self) -> np.ndarray:
        """(N, 7) camera-frame boxes ``x, y, z, h, w, l, ry`` (bottom-centre location)."""
        return np.concatenate([self.location, self.dimensions, self.rotation_y[:, None]], axis=1)


def _line_error(path: str, line_no: int, message: str) -> KittiFormatError:
    return KittiFormatError(f"{path}:{line_no}: {message}")


def _locate_bad_number(path: str, rows: list[list[str]], line_nos: list[int]) -> KittiFormatError:
    for row, line_no in zip(rows, line_nos):
        for col, token in enumerate(row[1:], start=1):
            try:
                float(token)
            except ValueError:
                return _line_error(
                    path,
                    line_no,
                    f"column {col + 1} ({_COLUMN_NAMES[col]}) is not a number: {token!r}",
                )
    return KittiFormatError(f"{path}: could not parse numbers")  # pragma: no cover


def _split_rows(text: str, *, path: str, kind: FileKind) -> tuple[list[list[str]], list[int]]:
    """Non-blank lines split into fields, with their 1-based line numbers; checks columns."""
    ncols = _NUM_COLUMNS[kind]
    rows: list[list[str]] = []
    line_nos: list[int] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        row = line.split()
        if not row:
            continue
        if len(row) != ncols:
            raise _line_error(
                path,
                line_no,
                f"expected {ncols} columns (KITTI {kind} format), found {len(row)}",
            )
        rows.append(row)
        line_nos.append(line_no)
    return rows, line_nos


def parse_kitti_text(text: str, *, path: str, kind: FileKind) -> tuple[list[str], np.ndarray]:
    """Parse the text of one KITTI file.

    Returns the class names and an ``(N, C - 1)`` float64 array of the numeric columns
    (C = 15 for labels, 16 for results). Blank lines are skipped. Raises
    :class:`KittiFormatError` (naming ``path`` and the 1-based line number) for a wrong
    column count, a non-numeric field, NaN or infinity, or a negative box size (the KITTI
    "not given" size ``-1 -1 -1`` is accepted).
    """
    ncols = _NUM_COLUMNS[kind]
    rows, line_nos = _split_rows(text, path=path, kind=kind)
    names = [row[0] for row in rows]
    if not rows:
        return names, np.zeros((0, ncols - 1))
    try:
        values = np.array([row[1:] for row in rows], dtype=np.float64)
    except ValueError:
        raise _locate_bad_number(path, rows, line_nos) from None
    _validate_values(values, path=path, line_nos=line_nos)
    return names, values


def parse_kitti_files(
    items: Sequence[tuple[str, str]], *, kind: FileKind
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parse many files at once: ``items`` are ``(path, text)``.

    Returns ``names`` (N,) str, ``values`` (N, C - 1) float64 for all lines of all files in
    order, and ``counts`` (F,) lines per file. Same checks and errors as
    :func:`parse_kitti_text` (one numpy conversion for everything; on an error the
    offending file is parsed alone to name the line).
    """
    ncols = _NUM_COLUMNS[kind]
    numbers: list[str] = []
    names: list[str] = []
    counts = np.zeros(len(items), dtype=np.int64)
    for k, (path, text) in enumerate(items):
        fast = _fast_tokens(text, ncols)
        if fast is None:  # irregular file: line by line (raises for a bad column count)
            rows, _ = _split_rows(text, path=path, kind=kind)
            fast = [row[0] for row in rows], [t for row in rows for t in row[1:]]
        counts[k] = len(fast[0])
        names += fast[0]
        numbers += fast[1]

    def reraise(bad_row: int | None) -> KittiFormatError:
        if bad_row is None:  # find the file that does not parse
            for path, text in items:
                parse_kitti_text(text, path=path, kind=kind)
        else:
            path, text = items[int(np.searchsorted(np.cumsum(counts), bad_row, side="right"))]
            parse_kitti_text(text, path=path, kind=kind)  # raises with the line number
        return KittiFormatError("could not parse the KITTI files")  # pragma: no cover

    if not names:
        return np.zeros((0,), dtype=str), np.zeros((0, ncols - 1)), counts
    try:
        values = np.array(numbers, dtype=np.float64).reshape(len(names), ncols - 1)
    except ValueError:
        raise reraise(None) from None
    finite = np.isfinite(values).all(axis=1)
    dims = values[:, 7:10]
    sizes_ok = ~(dims < 0).any(axis=1) | (dims == -1.0).all(axis=1)
    good = finite & sizes_ok
    if not good.all():
        raise reraise(int(np.argmin(good)))
    return np.array(names, dtype=str), values, counts


def _fast_tokens(text: str, ncols: int) -> tuple[list[str], list[str]] | None:
    """``(names, numeric tokens)`` of a regular file in one ``split``, else None.

    Regular: the tokens are ``ncols`` times the non-blank lines and every ``ncols``-th
    token (a class name) starts with a letter. A file with a line of the wrong length
    cannot pass unnoticed: a shifted name lands in a numeric column and fails the float
    conversion (or, for "nan"/"inf", the finiteness check), which re-parses the file
    line by line to report it.
    """
    tokens = text.split()
    if not tokens:
        return [], []
    n, rest = divmod(len(tokens), ncols)
    if rest:
        return None
    lines = text.splitlines()
    if len(lines) != n and sum(1 for line in lines if line and not line.isspace()) != n:
        return None
    names = tokens[::ncols]
    if not all(name[0].isalpha() for name in names):
        return None
    del tokens[::ncols]
    return names, tokens


def _validate_values(values: np.ndarray, *, path: str, line_nos: Sequence[int]) -> None:
    """Reject NaN/inf anywhere and negative sizes other than the all ``-1`` sentinel."""
    finite = np.isfinite(values)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise _line_error(
            path,
            line_nos[row],
            f"column {col + 2} ({_COLUMN_NAMES[col + 1]}) is {values[row, col]!r}, not a finite number",
        )
    dims = values[:, 7:10]
    not_given = (dims == -1.0).all(axis=1)
    bad = (dims < 0).any(axis=1) & ~not_given
    if bad.any():
        row = int(np.argmax(bad))
        h, w, l = dims[row]
        raise _line_error(
            path,
            line_nos[row],
            f"negative box size (h={h:g}, w={w:g}, l={l:g}); sizes must be >= 0, "
            "or -1 -1 -1 for 'not given'",
        )


def read_text(path: Path) -> str:
    """Read a file as UTF-8, raising :class:`KittiFormatError` if it is not UTF-8."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise KittiFormatError(
            f"{path}: not a UTF-8 text file (byte {err.start} is 0x{data[err.start]:02x})"
        ) from None


def read_kitti_file(
    path: str | Path, *, kind: FileKind, frame_id: str | None = None
) -> KittiObjects:
    """Read one KITTI label (``kind="label"``) or result (``kind="result"``) file."""
    path = Path(path)
    names, values = parse_kitti_text(read_text(path), path=str(path), kind=kind)
    return KittiObjects.from_columns(
        frame_id or path.stem, np.array(names, dtype=str), values, kind=kind, source=str(path)
    )


def _fmt(value: float) -> str:
    if not math.isfinite(value):
        raise ValueError(f"cannot write non-finite value {value!r} in KITTI format")
    return f"{value:.2f}"


def format_kitti_lines(objects: KittiObjects) -> str:
    """KITTI text for ``objects``: 16 columns when it has scores, else 15 (label format).

    Geometry is written with two decimals as in KITTI; scores with four.
    """
    lines = []
    for i in range(len(objects)):
        fields = [
            str(objects.names[i]),
            _fmt(objects.truncation[i]),
            str(int(objects.occlusion[i])),
            _fmt(objects.alpha[i]),
            *(_fmt(v) for v in objects.bbox[i]),
            *(_fmt(v) for v in objects.dimensions[i]),
            *(_fmt(v) for v in objects.location[i]),
            _fmt(objects.rotation_y[i]),
        ]
        if objects.score is not None:
            score = float(objects.score[i])
            if not math.isfinite(score):
                raise ValueError(f"cannot write non-finite score {score!r} in KITTI format")
            fields.append(f"{score:.4f}")
        lines.append(" ".join(fields))
    return "".join(line + "\n" for line in lines)
