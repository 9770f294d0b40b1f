"""Geometry and calibration, for numpy arrays and torch tensors alike.

Conventions (DESIGN.md): LiDAR frame x forward, y left, z up (metres); LiDAR boxes
``(x, y, z, dx, dy, dz, yaw)``; KITTI labels in the rectified camera frame (bottom-centre
location, ``(h, w, l)``, ``rotation_y``); image boxes ``(x1, y1, x2, y2)`` in original pixels.

Box overlaps in torch: axis-aligned IoU / GIoU (:mod:`~cod_core.geometry.aligned_iou`),
rotated BEV and 3D IoU (:mod:`~cod_core.geometry.rotated_iou`) and rotated NMS
(:mod:`~cod_core.geometry.nms`).
"""

from cod_core.geometry.aligned_iou import box_iou, generalized_box_iou, pairwise_box_iou
from cod_core.geometry.boxes import (
    BOX_EDGES,
    CORNER_SIGNS,
    box_corners,
    camera_to_lidar_boxes,
    lidar_to_camera_boxes,
    observation_angle,
    points_in_boxes,
    transform_points,
    wrap_angle,
)
from cod_core.geometry.calibration import Calibration, angles_from_rotation, rotation_from_angles
from cod_core.geometry.nms import multiclass_nms, rotated_nms
from cod_core.geometry.noise import CalibrationNoise, frame_seed
from cod_core.geometry.projection import (
    NEAR_PLANE,
    boxes3d_to_boxes2d,
    lidar_to_image,
    lidar_to_rect,
    points_in_image,
    rect_to_image,
    rect_to_lidar,
)
from cod_core.geometry.rotated_iou import BoxShapeError, boxes_bev_iou, boxes_iou3d

__all__ = [
    "BOX_EDGES",
    "CORNER_SIGNS",
    "NEAR_PLANE",
    "BoxShapeError",
    "Calibration",
    "CalibrationNoise",
    "angles_from_rotation",
    "box_corners",
    "box_iou",
    "boxes3d_to_boxes2d",
    "boxes_bev_iou",
    "boxes_iou3d",
    "camera_to_lidar_boxes",
    "frame_seed",
    "generalized_box_iou",
    "lidar_to_camera_boxes",
    "lidar_to_image",
    "lidar_to_rect",
    "multiclass_nms",
    "observation_angle",
    "pairwise_box_iou",
    "points_in_boxes",
    "points_in_image",
    "rect_to_image",
    "rect_to_lidar",
    "rotated_nms",
    "rotation_from_angles",
    "transform_points",
    "wrap_angle",
]
