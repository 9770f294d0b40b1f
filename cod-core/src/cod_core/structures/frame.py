"""One sensor frame: a point cloud, an image, the calibration and optional ground truth."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cod_core.geometry.calibration import Calibration
from cod_core.structures.annotations import Annotations


@dataclass(kw_only=True, eq=False)
class Frame:
    """A frame as every dataset adapter returns it.

    Attributes:
        frame_id: the dataset's id (``"000123"``), also the result file's stem.
        points: (N, 4) float32 ``(x, y, z, intensity)`` in the LiDAR frame.
        image: (H, W, 3) uint8 RGB, or None in LiDAR-only mode.
        calib: the dataset's own (true) calibration; None only for a LiDAR-only frame whose
            dataset ships no calibration (nothing can then be projected into an image).
        calib_used: the calibration projections use — ``calib`` itself, or a noisy copy
            (:class:`~cod_core.geometry.CalibrationNoise`) standing for a misaligned sensor.
        annotations: ground truth, or None for unlabelled frames.
        meta: free-form information from the adapter (source paths, dataset name, ...).
    """

    frame_id: str
    points: np.ndarray
    image: np.ndarray | None
    calib: Calibration | None
    annotations: Annotations | None = None
    calib_used: Calibration | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frame_id = str(self.frame_id)
        points = np.asarray(self.points)
        if points.ndim != 2 or points.shape[1] != 4:
            raise ValueError(f"frame {self.frame_id}: points must be (N, 4), got {points.shape}")
        self.points = points.astype(np.float32, copy=False)
        if self.image is not None:
            image = np.asarray(self.image)
            if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
                raise ValueError(
                    f"frame {self.frame_id}: image must be (H, W, 3) uint8 RGB, "
                    f"got {image.shape} {image.dtype}"
                )
            self.image = image
            if self.calib is None:
                raise ValueError(
                    f"frame {self.frame_id}: a frame with an image needs a calibration"
                )
            if self.calib.image_size is None:
                self.calib = self.calib.with_image_size(image.shape[:2])
        if self.calib_used is None:
            self.calib_used = self.calib
        elif self.calib is None:
            raise ValueError(f"frame {self.frame_id}: calib_used given without calib")
        elif self.calib_used.image_size is None and self.calib.image_size is not None:
            self.calib_used = self.calib_used.with_image_size(self.calib.image_size)

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(height, width)`` of the original image, when known."""
        if self.image is not None:
            return int(self.image.shape[0]), int(self.image.shape[1])
        return None if self.calib is None else self.calib.image_size
