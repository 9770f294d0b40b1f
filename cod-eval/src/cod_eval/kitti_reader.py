"""Reading KITTI label and result files: the one parser of KITTI lines in COD.

:func:`read_text` reads a regular UTF-8 file (a UTF-8 byte-order mark is dropped; a folder,
FIFO, device, dangling link or link loop is a one-line :class:`KittiFormatError`, never a
hang). :func:`parse_kitti_text` and :func:`parse_kitti_files` split it into lines; every
non-blank line must have exactly its kind's column count (15 label, 16 result) and obey
the value rules of :mod:`cod_eval.kitti_columns`, an inverted 2D box included (rejected
here; the devkit would score it silently, see :func:`~cod_eval.kitti_columns.inverted_box_rows`).
"""

from __future__ import annotations

import codecs
import errno
import os
import stat
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cod_eval.kitti_columns import (
    COLUMN_NAMES,
    NUM_COLUMNS,
    FileKind,
    KittiFormatError,
    bad_size_rows,
    describe_value,
    finite_as_float32,
    inverted_box_rows,
)
from cod_eval.kitti_objects import KittiObjects

__all__ = ["parse_kitti_files", "parse_kitti_text", "read_kitti_file", "read_text"]

_O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)  # a FIFO opens at once instead of waiting


def _not_regular(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "is a folder, not a file"
    if stat.S_ISFIFO(mode):
        return "is a FIFO (named pipe), not a regular file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a regular file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a regular file"
    return "is not a regular file"


def _open_regular(path: Path) -> int:
    try:
        fd = os.open(path, os.O_RDONLY | _O_NONBLOCK)
    except FileNotFoundError:
        if path.is_symlink():
            raise KittiFormatError(
                "dangling symbolic link (its target does not exist)", path=path
            ) from None
        raise KittiFormatError("file not found", path=path) from None
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise KittiFormatError("symbolic link loop", path=path) from None
        if isinstance(err, IsADirectoryError):
            raise KittiFormatError(_not_regular(stat.S_IFDIR), path=path) from None
        raise KittiFormatError(f"cannot read: {err.strerror}", path=path) from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise KittiFormatError(_not_regular(mode), path=path)
    return fd


def read_text(path: str | os.PathLike[str]) -> str:
    """The text of a regular UTF-8 file, without a leading byte-order mark.

    Raises :class:`KittiFormatError` naming the file for anything else (missing, a folder,
    a FIFO, a dangling link, a link loop, unreadable, not UTF-8).
    """
    path = Path(path)
    fd = _open_regular(path)
    try:
        with os.fdopen(fd, "rb") as handle:
            data = handle.read()
    except OSError as err:
        raise KittiFormatError(f"cannot read: {err.strerror}", path=path) from None
    skip = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        return data[skip:].decode("utf-8")
    except UnicodeDecodeError as err:
        at = err.start + skip
        raise KittiFormatError(
            f"not a UTF-8 text file (byte {at} is 0x{data[at]:02x})", path=path
        ) from None


def _tokenize(text: str, *, path: str, kind: FileKind) -> tuple[list[str], list[str], list[int]]:
    """``(names, numeric tokens, line numbers)`` of the non-blank lines, line by line.

    Each line is split on its own, so a short line next to a long one can never pass as
    two good lines with values shifted by a column.
    """
    ncols = NUM_COLUMNS[kind]
    names: list[str] = []
    numbers: list[str] = []
    line_nos: list[int] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        row = line.split()
        if not row:
            continue
        if len(row) != ncols:
            raise KittiFormatError(
                f"expected {ncols} columns (KITTI {kind} format), found {len(row)}",
                path=path,
                line=line_no,
                found_columns=len(row),
            )
        if "_" in line or not line.isascii():  # float() reads "532_25" as 53225 and
            # full-width digits as digits, which C's sscanf does not; a class name may hold "_"
            for col, token in enumerate(row[1:], start=1):
                if "_" in token or not token.isascii():
                    raise KittiFormatError(
                        f"column {col + 1} ({COLUMN_NAMES[col]}) is not a number: {token!r}",
                        path=path,
                        line=line_no,
                        bad_token=token,
                    )
        names.append(row[0])
        numbers += row[1:]
        line_nos.append(line_no)
    return names, numbers, line_nos


def _locate_bad_number(path: str, numbers: list[str], line_nos: list[int]) -> KittiFormatError:
    width = len(numbers) // max(len(line_nos), 1)
    for k, token in enumerate(numbers):
        try:
            float(token)
        except ValueError:
            col = k % width + 1
            return KittiFormatError(
                f"column {col + 1} ({COLUMN_NAMES[col]}) is not a number: {token!r}",
                path=path,
                line=line_nos[k // width],
                bad_token=token,
            )
    return KittiFormatError("could not parse numbers", path=path)  # pragma: no cover


def _validate_values(
    values: np.ndarray, *, path: str, line_nos: Sequence[int], allow_inverted: bool = False
) -> None:
    """Reject values that are not finite as float32, negative sizes but ``-1 -1 -1``, and
    (unless ``allow_inverted``) inverted 2D boxes."""
    finite = finite_as_float32(values)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        value = float(values[row, col])
        extra = "" if not np.isfinite(value) else " as float32 (|v| above 3.4e38)"
        raise KittiFormatError(
            f"column {col + 2} ({COLUMN_NAMES[col + 1]}) is {describe_value(value)}, "
            f"not a finite number{extra}",
            path=path,
            line=line_nos[row],
        )
    bad = bad_size_rows(values[:, 7:10])
    if bad.any():
        row = int(np.argmax(bad))
        h, w, l = (describe_value(v) for v in values[row, 7:10])
        raise KittiFormatError(
            f"negative box size (h={h}, w={w}, l={l}); sizes must be >= 0, "
            "or -1 -1 -1 for 'not given'",
            path=path,
            line=line_nos[row],
        )
    inverted = inverted_box_rows(values[:, 3:7])
    if inverted.any() and not allow_inverted:  # the devkit scores it as zero overlap
        row = int(np.argmax(inverted))
        x1, y1, x2, y2 = (describe_value(v) for v in values[row, 3:7])
        which = f"x1={x1} > x2={x2}" if values[row, 3] > values[row, 5] else f"y1={y1} > y2={y2}"
        raise KittiFormatError(
            f"inverted 2D box ({which}); a box needs x1 <= x2 and y1 <= y2",
            path=path,
            line=line_nos[row],
        )


def parse_kitti_text(
    text: str, *, path: str, kind: FileKind, allow_inverted: bool = False
) -> tuple[list[str], np.ndarray]:
    """Parse the text of one KITTI file.

    Returns the class names and an ``(N, C - 1)`` float64 array of the numeric columns
    (C = 15 for labels, 16 for results). Blank lines are skipped; a leading byte-order mark
    is dropped. Raises :class:`KittiFormatError` (naming ``path`` and the 1-based line
    number) for a wrong column count, a non-numeric field, a value not finite as float32,
    a negative box size (the KITTI "not given" size ``-1 -1 -1`` is accepted) or an
    inverted 2D box (``x1 > x2`` or ``y1 > y2``; ``allow_inverted`` keeps it, for text that
    no user wrote: in-memory objects keep the devkit's behaviour, see
    :func:`~cod_eval.kitti_columns.inverted_box_rows`).
    """
    ncols = NUM_COLUMNS[kind]
    names, numbers, line_nos = _tokenize(text.removeprefix("\ufeff"), path=path, kind=kind)
    if not names:
        return names, np.zeros((0, ncols - 1))
    try:
        values = np.array(numbers, dtype=np.float64).reshape(len(names), ncols - 1)
    except ValueError:
        raise _locate_bad_number(path, numbers, line_nos) from None
    _validate_values(values, path=path, line_nos=line_nos, allow_inverted=allow_inverted)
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
    ncols = NUM_COLUMNS[kind]
    numbers: list[str] = []
    names: list[str] = []
    counts = np.zeros(len(items), dtype=np.int64)
    for k, (path, text) in enumerate(items):
        file_names, file_numbers, _ = _tokenize(text.removeprefix("\ufeff"), path=path, kind=kind)
        counts[k] = len(file_names)
        names += file_names
        numbers += file_numbers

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
    good = (
        finite_as_float32(values).all(axis=1)
        & ~bad_size_rows(values[:, 7:10])
        & ~inverted_box_rows(values[:, 3:7])
    )
    if not good.all():
        raise reraise(int(np.argmin(good)))
    return np.array(names, dtype=str), values, counts


def read_kitti_file(
    path: str | os.PathLike[str], *, kind: FileKind, frame_id: str | None = None
) -> KittiObjects:
    """Read one KITTI label (``kind="label"``) or result (``kind="result"``) file."""
    path = Path(path)
    names, values = parse_kitti_text(read_text(path), path=str(path), kind=kind)
    return KittiObjects.from_columns(
        frame_id or path.stem, np.array(names, dtype=str), values, kind=kind, source=str(path)
    )
