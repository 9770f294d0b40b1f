"""Reading and writing the raw files of a dataset: atomic writes, point files and images.

Every reader raises :class:`cod_core.errors.CodInputError` (one line naming the file and the
problem) for bad input, never a traceback from deep inside numpy or OpenCV.
"""

from __future__ import annotations

import errno
import os
import stat
import struct
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from cod_core.errors import CodInputError

_UMASK = os.umask(0)
os.umask(_UMASK)


def dataset_root(root: str | os.PathLike[str]) -> Path:
    """``root`` as a Path; a one-line :class:`CodInputError` when the folder does not exist."""
    path = Path(root)
    if not path.is_dir():
        raise CodInputError("dataset root not found", path=path)
    return path


def regular_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path when it is a regular file (a symbolic link to one is fine).

    Raises:
        CodInputError: one line naming the file: not found, a dangling symbolic link, a
            symbolic link loop, a directory, a FIFO/socket/device (never opened: reading a FIFO
            would hang), or not readable.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        if path.is_symlink():
            raise CodInputError(f"{what} file is a dangling symbolic link", path=path) from None
        raise CodInputError(f"{what} file not found", path=path) from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise CodInputError(f"{what} file is a symbolic link loop", path=path) from None
        raise CodInputError(f"{what} file unreadable ({exc.strerror})", path=path) from None
    if stat.S_ISDIR(mode):
        raise CodInputError(f"{what} path is a directory, not a file", path=path)
    if not stat.S_ISREG(mode):
        raise CodInputError(
            f"{what} path is not a regular file (FIFO, socket or device)", path=path
        )
    return path


def read_file_bytes(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of the regular file ``path`` (:func:`regular_file`), one-line errors only."""
    path = regular_file(path, what)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise CodInputError(f"{what} file unreadable ({exc.strerror})", path=path) from None


def read_file_text(path: str | os.PathLike[str], what: str) -> str:
    """The UTF-8 text of the regular file ``path``; a UTF-8 byte-order mark is dropped."""
    raw = read_file_bytes(path, what)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CodInputError(
            f"{what} file is not UTF-8 text (byte {exc.start}: {raw[exc.start : exc.start + 1]!r})",
            path=path,
        ) from None


def frame_key(frame_id: str | int) -> str | int:
    """What makes two spellings of a frame id the same frame: the number of an all-digit id
    (``3``, ``000003``), else the id itself."""
    if isinstance(frame_id, int):
        return frame_id
    return int(frame_id) if frame_id.isascii() and frame_id.isdigit() else frame_id


def read_id_list(path: str | os.PathLike[str]) -> list[str]:
    """Frame ids of a split list (``ImageSets/{split}.txt``): one per line, blank lines skipped.

    Raises:
        CodInputError: a frame listed twice, as the same id or as the same number written
            differently (``3`` and ``000003``): it would be read, trained on and counted twice.
            The message names both lines.
    """
    text = read_file_text(path, "split list")
    ids: list[str] = []
    first: dict[str | int, tuple[int, str]] = {}
    for line_no, line in enumerate(text.splitlines(), start=1):
        token = line.strip()
        if not token:
            continue
        key = frame_key(token)
        if key in first:
            before, spelled = first[key]
            where = (
                f"lines {before} and {line_no}"
                if spelled == token
                else f"line {before} as {spelled!r}, line {line_no} as {token!r}"
            )
            shown = repr(token) if spelled == token else str(key)
            raise CodInputError(
                f"frame {shown} listed twice ({where}); it would count twice", path=path
            )
        first[key] = (line_no, token)
        ids.append(token)
    return ids


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes | memoryview | np.ndarray) -> None:
    """Write ``data`` (bytes or a contiguous array's buffer, written as is) to ``path`` through a
    temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:  # mkdir would say only "File exists", naming the folder
        raise CodInputError(f"cannot write here: {blocking} is a file, not a folder", path=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # as open() would create it (mkstemp makes it 0600)
        with os.fdopen(fd, "wb") as handle:
            handle.write(
                memoryview(np.ascontiguousarray(data)) if isinstance(data, np.ndarray) else data
            )
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` atomically (see :func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def check_points(points: np.ndarray, path: str | os.PathLike[str]) -> np.ndarray:
    """``points (N, 4)`` as float32, or :class:`CodInputError` when a coordinate is NaN or infinite.

    Wider input (float64) is checked *after* the cast: a value finite in float64 but too large
    for float32 (1e300) is reported as such, never turned into ``inf``.
    """
    points = np.asarray(points)
    if points.dtype != np.float32:
        wide = np.abs(points[np.isfinite(points)])
        if wide.size and float(wide.max()) > _FLOAT32_MAX:
            raise CodInputError(
                f"a value ({float(wide.max()):.3g}) is too large for float32", path=path
            )
        points = points.astype(np.float32)
    bad = ~np.isfinite(points[:, :3]).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise CodInputError(
            f"{int(bad.sum())} of {len(points)} points have NaN or infinite coordinates (first at index {first})",
            path=path,
        )
    if not np.isfinite(points[:, 3]).all():
        raise CodInputError("intensity holds NaN or infinite values", path=path)
    return points


def read_velodyne_bin(path: str | os.PathLike[str]) -> np.ndarray:
    """A KITTI ``velodyne/*.bin`` file: float32 little-endian ``x, y, z, intensity`` per point.

    Returns:
        (N, 4) float32 in the LiDAR frame; an empty file gives a (0, 4) array.
    """
    path = Path(path)
    raw = read_file_bytes(path, "point cloud")
    if len(raw) % 16:
        raise CodInputError(
            f"size {len(raw)} bytes is not a multiple of 16 (4 float32 per point: x, y, z, intensity)",
            path=path,
        )
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, 4)
    return check_points(points, path).copy()


@contextmanager
def native_stderr_captured() -> Iterator[list[str]]:
    """Catch what C libraries (libpng, libjpeg inside OpenCV) print to file descriptor 2.

    Yields a list that holds the captured lines once the block ends; nothing reaches the
    terminal. The descriptor is process-wide: another thread's output in the same moment is
    caught too (and kept in the list).
    """
    lines: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable descriptor 2 (embedded interpreters)
        yield lines
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode("utf-8", errors="replace")
            lines.extend(line for line in text.splitlines() if line.strip())


def read_image_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB; the decoder's own messages (libpng warnings) are
    not printed, and a decoder error is part of the one-line :class:`CodInputError`."""
    path = Path(path)
    data = np.frombuffer(read_file_bytes(path, "image"), dtype=np.uint8)
    with native_stderr_captured() as chatter:
        image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        detail = f" ({chatter[0].strip()[:100]})" if chatter else ""
        raise CodInputError(f"not a readable image (PNG/JPEG){detail}", path=path)
    return np.ascontiguousarray(image[..., ::-1])


def image_size_from_header(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """``(height, width)`` of a PNG or JPEG read from its header only, or None if unknown."""
    try:
        with open(regular_file(path, "image"), "rb") as handle:
            head = handle.read(64 * 1024)
    except (OSError, CodInputError):
        return None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
        width, height = struct.unpack(">II", head[16:24])
        return int(height), int(width)
    if head[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(head):
            if head[i] != 0xFF:
                i += 1
                continue
            marker = head[i + 1]
            length = struct.unpack(">H", head[i + 2 : i + 4])[0]
            if marker in (
                0xC0,
                0xC1,
                0xC2,
                0xC3,
                0xC5,
                0xC6,
                0xC7,
                0xC9,
                0xCA,
                0xCB,
                0xCD,
                0xCE,
                0xCF,
            ):
                height, width = struct.unpack(">HH", head[i + 5 : i + 9])
                return int(height), int(width)
            i += 2 + length
    return None
