"""Geometry and calibration, for numpy arrays and torch tensors alike.

Conventions (DESIGN.md): LiDAR frame x forward, y left, z up (metres); LiDAR boxes
``(x, y, z, dx, dy, dz, yaw)``; KITTI labels in the rectified camera frame (bottom-centre
location, ``(h, w, l)``, ``rotation_y``); image boxes ``(x1, y1, x2, y2)`` in original pixels.
"""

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

__all__ = [
    "BOX_EDGES",
    "CORNER_SIGNS",
    "NEAR_PLANE",
    "Calibration",
    "CalibrationNoise",
    "angles_from_rotation",
    "box_corners",
    "boxes3d_to_boxes2d",
    "camera_to_lidar_boxes",
    "frame_seed",
    "lidar_to_camera_boxes",
    "lidar_to_image",
    "lidar_to_rect",
    "observation_angle",
    "points_in_boxes",
    "points_in_image",
    "rect_to_image",
    "rect_to_lidar",
    "rotation_from_angles",
    "transform_points",
    "wrap_angle",
]
