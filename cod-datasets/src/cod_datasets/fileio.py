"""Reading and writing the raw files of a dataset: atomic writes, point files and images.

Every reader raises :class:`cod_core.errors.CodInputError` (one line naming the file and the
problem) for bad input, never a traceback from deep inside numpy or OpenCV.
"""

from __future__ import annotations

import os
import struct
import tempfile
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


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes | memoryview | np.ndarray) -> None:
    """Write ``data`` (bytes or a contiguous array's buffer, written as is) to ``path`` through a
    temporary file in the same folder and ``os.replace``."""
    path = Path(path)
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


def check_points(points: np.ndarray, path: str | os.PathLike[str]) -> np.ndarray:
    """``points (N, 4)`` as float32, or :class:`CodInputError` when a coordinate is NaN or infinite."""
    bad = ~np.isfinite(points[:, :3]).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise CodInputError(
            f"{int(bad.sum())} of {len(points)} points have NaN or infinite coordinates (first at index {first})",
            path=path,
        )
    if not np.isfinite(points[:, 3]).all():
        raise CodInputError("intensity holds NaN or infinite values", path=path)
    return points.astype(np.float32, copy=False)


def read_velodyne_bin(path: str | os.PathLike[str]) -> np.ndarray:
    """A KITTI ``velodyne/*.bin`` file: float32 little-endian ``x, y, z, intensity`` per point.

    Returns:
        (N, 4) float32 in the LiDAR frame; an empty file gives a (0, 4) array.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CodInputError("point cloud file not found", path=path) from None
    if len(raw) % 16:
        raise CodInputError(
            f"size {len(raw)} bytes is not a multiple of 16 (4 float32 per point: x, y, z, intensity)",
            path=path,
        )
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, 4)
    return check_points(points, path).copy()


def read_image_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB."""
    path = Path(path)
    if not path.is_file():
        raise CodInputError("image file not found", path=path)
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise CodInputError("not a readable image (PNG/JPEG)", path=path)
    return np.ascontiguousarray(image[..., ::-1])


def image_size_from_header(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """``(height, width)`` of a PNG or JPEG read from its header only, or None if unknown."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(64 * 1024)
    except OSError:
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
