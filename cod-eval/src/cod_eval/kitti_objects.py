"""One frame's KITTI objects in memory (:class:`KittiObjects`), checked by the value rules
of :mod:`cod_eval.kitti_columns`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cod_eval.kitti_columns import FileKind, bad_size_rows, finite_as_float32

__all__ = ["KittiObjects"]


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

    Every number must be finite as float32 and sizes >= 0 (or ``-1 -1 -1``), as in files.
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
            if dtype is np.float64 and not finite_as_float32(value).all():
                raise ValueError(
                    f"frame {self.frame_id!r}: {name} contains NaN or infinity "
                    "(or a magnitude beyond float32's 3.4e38)"
                )
            setattr(self, name, value)
        if bad_size_rows(self.dimensions).any():
            raise ValueError(
                f"frame {self.frame_id!r}: negative box size (sizes must be >= 0, or -1 -1 -1)"
            )
        if self.score is not None:
            score = np.asarray(self.score, dtype=np.float64).reshape(-1)
            if score.shape != (n,):
                raise ValueError(
                    f"frame {self.frame_id!r}: score has shape {score.shape}, expected ({n},)"
                )
            if not finite_as_float32(score).all():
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
        as returned by :func:`~cod_eval.kitti_reader.parse_kitti_text` (already validated,
        so no checks here)."""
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
