"""PCD point clouds (ASCII, binary and LZF ``binary_compressed``) through pypcd4.

:func:`read_pcd` returns ``(N, 4) float32`` ``x, y, z, intensity`` in the file's frame. A file
without an intensity field gets zeros (reported in the returned info); one without ``x``, ``y``
and ``z`` is an error, and so is a header that disagrees with the data: ``WIDTH × HEIGHT`` must
equal ``POINTS``, and the data must hold exactly ``POINTS`` points (ASCII lines, binary rows or
the decompressed size of ``binary_compressed``), never read as a shorter cloud.
"""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path

import numpy as np

from cod_core.errors import CodInputError
from cod_datasets.fileio import atomic_write_bytes, check_points, read_file_bytes

_INTENSITY_NAMES = ("intensity", "i", "reflectance", "reflectivity", "remission")


def _header(raw: bytes, path: Path) -> tuple[dict[str, list[str]], int]:
    """The header's ``KEY: tokens`` (keys upper case) and the offset of the data after ``DATA``."""
    header: dict[str, list[str]] = {}
    offset = 0
    while offset < len(raw):
        end = raw.find(b"\n", offset)
        end = len(raw) if end < 0 else end + 1
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end
        if not line or line.startswith("#"):
            continue
        key, *tokens = line.split()
        header[key.upper()] = tokens
        if key.upper() == "DATA":
            return header, offset
    raise CodInputError("PCD header has no DATA line", path=path)


def _count(header: dict[str, list[str]], key: str, path: Path, default: int | None = None) -> int:
    tokens = header.get(key)
    if not tokens:
        if default is None:
            raise CodInputError(f"PCD header has no {key}", path=path)
        return default
    try:
        value = int(tokens[0])
    except ValueError:
        raise CodInputError(
            f"PCD header {key} is not a whole number ({tokens[0]!r})", path=path
        ) from None
    if value < 0:
        raise CodInputError(f"PCD header {key} is negative ({value})", path=path)
    return value


def check_pcd_size(raw: bytes, path: Path) -> None:
    """Raise :class:`CodInputError` when the header's point count disagrees with itself or with
    the data (see the module docstring)."""
    header, offset = _header(raw, path)
    points = _count(header, "POINTS", path)
    width = _count(header, "WIDTH", path, default=points)
    height = _count(header, "HEIGHT", path, default=1)
    if width * height != points:
        raise CodInputError(
            f"PCD header WIDTH x HEIGHT = {width} x {height} = {width * height} "
            f"but POINTS = {points}",
            path=path,
        )
    encoding = (header.get("DATA") or [""])[0].lower()
    try:
        sizes = [int(v) for v in header.get("SIZE", [])]
        counts = [int(v) for v in header.get("COUNT", [])] or [1] * len(sizes)
    except ValueError:
        return  # pypcd4 reports a malformed SIZE/COUNT
    row = sum(a * b for a, b in zip(sizes, counts))
    data = raw[offset:]

    def mismatch(found: int | str) -> CodInputError:
        return CodInputError(
            f"PCD header promises POINTS {points} but the {encoding} data holds {found}", path=path
        )

    if encoding == "ascii":
        rows = sum(1 for line in data.splitlines() if line.strip())
        if rows != points:
            raise mismatch(f"{rows} lines")
    elif encoding == "binary" and row:
        if len(data) // row != points:
            raise mismatch(f"{len(data) // row} points ({len(data)} bytes of {row}-byte rows)")
    elif encoding == "binary_compressed" and row and points:
        if len(data) < 8:
            raise mismatch("no compressed block")
        compressed, uncompressed = struct.unpack("<II", data[:8])
        if uncompressed != points * row:
            raise mismatch(f"{uncompressed / row:g} points ({uncompressed} bytes decompressed)")
        if len(data) - 8 < compressed:
            raise mismatch(f"{len(data) - 8} of its {compressed} compressed bytes")


def read_pcd(
    path: str | os.PathLike[str], *, drop_invalid: bool = False
) -> tuple[np.ndarray, dict[str, object]]:
    """Read a PCD file.

    Args:
        path: the ``.pcd`` file.
        drop_invalid: drop points with NaN/infinite coordinates (organized clouds mark missing
            returns so) instead of raising.

    Returns:
        ``(points (N, 4) float32, info)`` with ``info`` holding the fields, the encoding, the
        intensity field used (or None) and how many invalid points were dropped.
    """
    from pypcd4 import PointCloud

    path = Path(path)
    raw = read_file_bytes(path, "point cloud")
    if not raw.lstrip().startswith((b"#", b"VERSION", b"FIELDS")):
        raise CodInputError("not a PCD file (no PCD header)", path=path)
    check_pcd_size(raw, path)
    try:
        cloud = PointCloud.from_fileobj(io.BufferedReader(io.BytesIO(raw)))  # type: ignore[arg-type]
    except Exception as exc:  # pypcd4 raises many kinds for a corrupt file
        raise CodInputError(
            f"unreadable PCD ({type(exc).__name__}: {str(exc)[:120]})", path=path
        ) from None
    fields = [str(f) for f in cloud.fields]
    lower = {f.lower(): f for f in fields}
    missing = [axis for axis in ("x", "y", "z") if axis not in lower]
    if missing:
        raise CodInputError(
            f"PCD has no {'/'.join(missing)} field (fields: {' '.join(fields)})", path=path
        )
    data = cloud.pc_data
    if len(data) != int(cloud.metadata.points):
        raise CodInputError(
            f"PCD header promises POINTS {cloud.metadata.points} but {len(data)} were read",
            path=path,
        )
    intensity_field = next((lower[n] for n in _INTENSITY_NAMES if n in lower), None)
    n = len(data)
    # Kept in float64 until checked: a value finite there but too large for float32 is an
    # error (check_points), not an inf.
    points = np.zeros((n, 4), np.float64)
    for col, axis in enumerate(("x", "y", "z")):
        points[:, col] = np.asarray(data[lower[axis]], dtype=np.float64).reshape(n)
    if intensity_field is not None:
        points[:, 3] = np.asarray(data[intensity_field], dtype=np.float64).reshape(n)
    dropped = 0
    if drop_invalid:  # NaN/inf points only: a too-large finite value is still an error
        ok = np.isfinite(points).all(axis=1)
        dropped = int((~ok).sum())
        points = points[ok]
    points = check_points(points, path)
    info: dict[str, object] = {
        "fields": fields,
        "encoding": str(cloud.metadata.data.value),
        "intensity_field": intensity_field,
        "dropped_invalid": dropped,
    }
    return points, info


def write_pcd(path: str | os.PathLike[str], points: np.ndarray, *, compressed: bool = True) -> None:
    """Write ``points (N, 4)`` as a PCD v0.7 with fields ``x y z intensity`` (float32), atomically."""
    from pypcd4 import Encoding, PointCloud

    cloud = PointCloud.from_xyzi_points(np.ascontiguousarray(points, dtype=np.float32))
    buffer = io.BytesIO()
    cloud.save(buffer, encoding=Encoding.BINARY_COMPRESSED if compressed else Encoding.BINARY)
    atomic_write_bytes(path, buffer.getvalue())
