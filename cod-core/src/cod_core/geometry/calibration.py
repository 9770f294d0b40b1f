"""Camera–LiDAR calibration: KITTI calib files and DAIR-V2X-I calibration JSON.

Frames
------
- LiDAR (velodyne): x forward, y left, z up, metres.
- Rectified camera (KITTI ``rect``): x right, y down, z forward, metres.
- Image: pixels of the original image, ``u`` right, ``v`` down.

A point ``p`` (LiDAR) maps to the rectified camera frame as ``R0_rect @ (Tr_velo_to_cam @ [p, 1])``
and to the image through ``P2``.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass, field, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from cod_core.errors import CodInputError

_REQUIRED_KITTI_KEYS = {"P2": (3, 4), "R0_rect": (3, 3), "Tr_velo_to_cam": (3, 4)}


def _as_matrix(value: Any, shape: tuple[int, int], *, key: str, path: str | None) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CodInputError(f"key {key!r} holds a non-numeric entry ({exc})", path=path) from None
    if array.size != shape[0] * shape[1]:
        raise CodInputError(
            f"key {key!r} has {array.size} values, expected {shape[0] * shape[1]} "
            f"for a {shape[0]}x{shape[1]} matrix",
            path=path,
        )
    array = array.reshape(shape)
    if not np.all(np.isfinite(array)):
        raise CodInputError(f"key {key!r} holds NaN or infinite values", path=path)
    return array


#: Smallest |determinant| accepted for the 3x3 rotations and the camera matrix: a singular one
#: (an all-zero DAIR rotation, a zeroed R0_rect) cannot be inverted, and every box or point
#: mapped through it would be wrong.
_MIN_ABS_DET = 1e-6


def _check_invertible(matrix: np.ndarray, *, key: str, path: str | None) -> None:
    det = float(np.linalg.det(matrix))
    if not abs(det) >= _MIN_ABS_DET:
        raise CodInputError(
            f"key {key!r} is singular (determinant {det:.3g}); a rotation has determinant 1",
            path=path,
        )


def _unique_pairs(pairs: list[tuple[str, Any]], path: str | PathLike[str]) -> dict[str, Any]:
    """``json`` object hook: a key given twice in one object is an error (json keeps the last)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise CodInputError(f"key {key!r} given twice", path=path)
        out[key] = value
    return out


@dataclass(frozen=True, kw_only=True, eq=False)
class Calibration:
    """One frame's calibration.

    Attributes:
        P2: (3, 4) projection of the rectified camera frame into the left colour image.
        R0_rect: (3, 3) rectifying rotation.
        Tr_velo_to_cam: (3, 4) rigid transform LiDAR → (unrectified) camera.
        image_size: ``(height, width)`` of the original image in pixels, when known.
        source: the file(s) the calibration was read from, for error messages.
    """

    P2: np.ndarray
    R0_rect: np.ndarray
    Tr_velo_to_cam: np.ndarray
    image_size: tuple[int, int] | None = None
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for key, shape in _REQUIRED_KITTI_KEYS.items():
            matrix = _as_matrix(getattr(self, key), shape, key=key, path=self.source).copy()
            matrix.setflags(write=False)
            object.__setattr__(self, key, matrix)
        _check_invertible(self.R0_rect, key="R0_rect", path=self.source)
        _check_invertible(self.Tr_velo_to_cam[:, :3], key="Tr_velo_to_cam", path=self.source)
        _check_invertible(self.P2[:, :3], key="P2", path=self.source)
        if self.image_size is not None:
            h, w = (int(v) for v in self.image_size)
            if h <= 0 or w <= 0:
                raise CodInputError(
                    f"image size must be positive, got {self.image_size}", path=self.source
                )
            object.__setattr__(self, "image_size", (h, w))

    # ------------------------------------------------------------------ parsing
    @classmethod
    def from_kitti_text(
        cls, text: str, *, source: str | None = None, image_size: tuple[int, int] | None = None
    ) -> Calibration:
        """Parse the text of a KITTI ``calib/*.txt`` file (``KEY: v1 v2 ...`` per line).

        A key given twice (or under two of its spellings, ``R0_rect`` and ``R_rect``) is an
        error, as is a singular ``R0_rect``, ``Tr_velo_to_cam`` rotation or ``P2`` camera
        matrix.
        """
        values: dict[str, list[str]] = {}
        first_line: dict[str, int] = {}
        for number, raw in enumerate(text.splitlines(), start=1):
            line = raw.strip()
            if not line:
                continue
            if ":" not in line:
                raise CodInputError(
                    f"line {number} is not 'KEY: values': {line[:60]!r}", path=source
                )
            key, rest = line.split(":", 1)
            key = key.strip()
            if key in values:
                raise CodInputError(
                    f"key {key!r} given twice (lines {first_line[key]} and {number})", path=source
                )
            values[key], first_line[key] = rest.split(), number
        # Some KITTI-derived sets spell the keys R_rect / Tr_velo_cam.
        aliases = {"R0_rect": ("R_rect",), "Tr_velo_to_cam": ("Tr_velo_cam",)}
        parsed: dict[str, np.ndarray] = {}
        for key, shape in _REQUIRED_KITTI_KEYS.items():
            spellings = [k for k in (key, *aliases.get(key, ())) if k in values]
            if not spellings:
                raise CodInputError(f"missing key {key!r}", path=source)
            if len(spellings) > 1:
                raise CodInputError(
                    f"key {key!r} given twice (as {' and '.join(map(repr, spellings))})",
                    path=source,
                )
            found = spellings[0]
            parsed[key] = _as_matrix(values[found], shape, key=key, path=source)
        return cls(**parsed, image_size=image_size, source=source)

    @classmethod
    def from_kitti_file(
        cls, path: str | PathLike[str], *, image_size: tuple[int, int] | None = None
    ) -> Calibration:
        """Read a KITTI calibration file. Raises :class:`CodInputError` naming the file and key."""
        path = Path(path)
        _refuse_special_file(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise CodInputError("calibration file not found", path=path) from None
        except UnicodeDecodeError:
            raise CodInputError("calibration file is not UTF-8 text", path=path) from None
        except OSError as exc:
            raise CodInputError(_os_problem("calibration", exc), path=path) from None
        return cls.from_kitti_text(text, source=str(path), image_size=image_size)

    @classmethod
    def from_dair_json(
        cls,
        *,
        intrinsic_path: str | PathLike[str],
        extrinsic_path: str | PathLike[str],
        image_size: tuple[int, int] | None = None,
    ) -> Calibration:
        """Read DAIR-V2X-I ``calib/camera_intrinsic/{id}.json`` (``cam_K``, row-major 3×3) and
        ``calib/virtuallidar_to_camera/{id}.json`` (``rotation`` 3×3, ``translation`` 3×1).

        DAIR images are undistorted, so ``P2 = [K | 0]`` and ``R0_rect = I``. A key given twice
        in one JSON object, a singular ``rotation`` or ``cam_K`` is an error naming its file.
        """
        intrinsic = _read_json(intrinsic_path)
        extrinsic = _read_json(extrinsic_path)
        source = f"{intrinsic_path} + {extrinsic_path}"
        if "cam_K" not in intrinsic:
            raise CodInputError("missing key 'cam_K'", path=intrinsic_path)
        K = _as_matrix(intrinsic["cam_K"], (3, 3), key="cam_K", path=str(intrinsic_path))
        transform = extrinsic.get("transform", extrinsic)
        for key in ("rotation", "translation"):
            if key not in transform:
                raise CodInputError(f"missing key {key!r}", path=extrinsic_path)
        R = _as_matrix(transform["rotation"], (3, 3), key="rotation", path=str(extrinsic_path))
        _check_invertible(R, key="rotation", path=str(extrinsic_path))
        _check_invertible(K, key="cam_K", path=str(intrinsic_path))
        t = _as_matrix(
            transform["translation"], (3, 1), key="translation", path=str(extrinsic_path)
        )
        P2 = np.concatenate([K, np.zeros((3, 1))], axis=1)
        return cls(
            P2=P2,
            R0_rect=np.eye(3),
            Tr_velo_to_cam=np.concatenate([R, t], axis=1),
            image_size=image_size,
            source=source,
        )

    # ------------------------------------------------------------------ writing
    def to_kitti_text(self) -> str:
        """The calibration as a KITTI calib file (P0–P3, R0_rect, Tr_velo_to_cam, Tr_imu_to_velo).

        P0, P1 and P3 repeat P2 and Tr_imu_to_velo is the identity: COD uses only the left colour
        camera, but the devkit and common readers expect every key.
        """

        def row(key: str, matrix: np.ndarray) -> str:
            return key + ": " + " ".join(f"{v:.12e}" for v in matrix.reshape(-1))

        identity = np.concatenate([np.eye(3), np.zeros((3, 1))], axis=1)
        lines = [row(f"P{i}", self.P2) for i in range(4)]
        lines += [row("R0_rect", self.R0_rect), row("Tr_velo_to_cam", self.Tr_velo_to_cam)]
        lines.append(row("Tr_imu_to_velo", identity))
        return "\n".join(lines) + "\n"

    # ------------------------------------------------------------------ derived matrices
    @property
    def velo_to_rect(self) -> np.ndarray:
        """(4, 4) homogeneous transform LiDAR → rectified camera."""
        R0 = np.eye(4)
        R0[:3, :3] = self.R0_rect
        Tr = np.eye(4)
        Tr[:3, :] = self.Tr_velo_to_cam
        return R0 @ Tr

    @property
    def rect_to_velo(self) -> np.ndarray:
        """(4, 4) homogeneous transform rectified camera → LiDAR."""
        return np.linalg.inv(self.velo_to_rect)

    def with_image_size(self, image_size: tuple[int, int]) -> Calibration:
        """The same calibration with ``image_size`` (height, width) set."""
        return replace(self, image_size=image_size)

    def with_tr_velo_to_cam(self, Tr_velo_to_cam: np.ndarray) -> Calibration:
        """The same calibration with another LiDAR → camera transform (3, 4)."""
        return replace(self, Tr_velo_to_cam=Tr_velo_to_cam)

    def allclose(self, other: Calibration, *, atol: float = 1e-9) -> bool:
        """Whether the three matrices agree within ``atol``."""
        return all(
            np.allclose(getattr(self, k), getattr(other, k), atol=atol)
            for k in _REQUIRED_KITTI_KEYS
        )

    def __repr__(self) -> str:
        t = self.Tr_velo_to_cam[:, 3]
        f = self.P2[0, 0]
        return (
            f"Calibration(f={f:.1f}px, t_velo_to_cam=({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}) m, "
            f"image_size={self.image_size}, source={self.source!r})"
        )


def _read_json(path: str | PathLike[str]) -> dict[str, Any]:
    _refuse_special_file(path)
    try:
        with open(path, encoding="utf-8") as handle:
            data = json.load(handle, object_pairs_hook=lambda pairs: _unique_pairs(pairs, path))
    except FileNotFoundError:
        raise CodInputError("calibration file not found", path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CodInputError(f"not valid JSON ({exc})", path=path) from None
    except OSError as exc:
        raise CodInputError(_os_problem("calibration", exc), path=path) from None
    if not isinstance(data, dict):
        raise CodInputError("expected a JSON object at the top level", path=path)
    return data


def _os_problem(what: str, exc: OSError) -> str:
    """One line for an unreadable path: a folder, a symlink loop, no permission, ..."""
    if isinstance(exc, IsADirectoryError):
        return f"{what} path is a directory, not a file"
    return f"{what} file unreadable ({exc.strerror or type(exc).__name__})"


def _refuse_special_file(path: str | PathLike[str]) -> None:
    """A FIFO, socket or device in place of a calibration file is an error (reading a FIFO
    would wait forever); a missing path or a directory is left to ``open`` to report."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise CodInputError(
            "calibration path is not a regular file (FIFO, socket or device)", path=path
        )


def rotation_from_angles(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices ``Rz(γ) @ Ry(β) @ Rx(α)`` from angles (..., 3) = (α, β, γ) in radians.

    Returns (..., 3, 3).
    """
    a = np.asarray(angles, dtype=np.float64)
    ca, cb, cg = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sa, sb, sg = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    row0 = np.stack([cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa], axis=-1)
    row1 = np.stack([sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa], axis=-1)
    row2 = np.stack([-sb, cb * sa, cb * ca], axis=-1)
    return np.stack([row0, row1, row2], axis=-2)


def angles_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_from_angles` for |β| < π/2: (..., 3, 3) → (..., 3)."""
    R = np.asarray(rotation, dtype=np.float64)
    beta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    alpha = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    gamma = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([alpha, beta, gamma], axis=-1)


__all__ = ["Calibration", "angles_from_rotation", "rotation_from_angles"]
