"""PCD point clouds (ASCII, binary and LZF ``binary_compressed``) through pypcd4.

:func:`read_pcd` returns ``(N, 4) float32`` ``x, y, z, intensity`` in the file's frame. A file
without an intensity field gets zeros (reported in the returned info); one without ``x``, ``y``
and ``z`` is an error.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from cod_core.errors import CodInputError
from cod_datasets.fileio import atomic_write_bytes, check_points

_INTENSITY_NAMES = ("intensity", "i", "reflectance", "reflectivity", "remission")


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
    if not path.is_file():
        raise CodInputError("point cloud file not found", path=path)
    raw = path.read_bytes()
    if not raw.lstrip().startswith((b"#", b"VERSION", b"FIELDS")):
        raise CodInputError("not a PCD file (no PCD header)", path=path)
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
    intensity_field = next((lower[n] for n in _INTENSITY_NAMES if n in lower), None)
    n = len(data)
    points = np.zeros((n, 4), np.float32)
    for col, axis in enumerate(("x", "y", "z")):
        points[:, col] = np.asarray(data[lower[axis]], dtype=np.float32).reshape(n)
    if intensity_field is not None:
        points[:, 3] = np.asarray(data[intensity_field], dtype=np.float32).reshape(n)
    dropped = 0
    if drop_invalid:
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
