"""The short training check for any Detector3D, re-exported from where it lives,
:mod:`cod_core.engine.short_training` (``train_steps``, ``kitti_ap``, ``predict_frames``,
``recalibrate_batchnorm``), and the one frame/detections → KITTI conversion,
:mod:`cod_core.kitti_objects` (``frame_to_kitti``, ``detections_to_kitti``)."""

from __future__ import annotations

from cod_core.engine.short_training import (
    kitti_ap,
    predict_frames,
    recalibrate_batchnorm,
    train_steps,
)
from cod_core.kitti_objects import detections_to_kitti, frame_to_kitti

__all__ = [
    "detections_to_kitti",
    "frame_to_kitti",
    "kitti_ap",
    "predict_frames",
    "recalibrate_batchnorm",
    "train_steps",
]
