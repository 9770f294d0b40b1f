"""Re-exports of the box overlaps that live in :mod:`cod_core.geometry` (rotated BEV / 3D IoU,
nearest-BEV IoU, axis-aligned IoU), kept so that ``cod_detectors.ops.iou3d`` imports work."""

from __future__ import annotations

from cod_core.geometry.aligned_iou import box_iou as boxes_aligned_iou_2d
from cod_core.geometry.rotated_iou import (
    BoxShapeError,
    bev_corners,
    boxes_bev_intersection_paired,
    boxes_bev_iou,
    boxes_iou3d,
    boxes_nearest_bev,
    boxes_nearest_bev_iou,
)

__all__ = [
    "BoxShapeError",
    "bev_corners",
    "boxes_aligned_iou_2d",
    "boxes_bev_intersection_paired",
    "boxes_bev_iou",
    "boxes_iou3d",
    "boxes_nearest_bev",
    "boxes_nearest_bev_iou",
]
