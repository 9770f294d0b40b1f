"""3D boxes: corners, and KITTI camera labels ⇄ LiDAR-frame boxes.

A LiDAR box is ``(x, y, z, dx, dy, dz, yaw)``: centre (LiDAR frame, metres), length along the
heading, width, height, and yaw about +z counter-clockwise from +x.

A KITTI label is in the rectified camera frame: ``location`` the bottom centre (x right, y down,
z forward), ``dimensions`` as ``(h, w, l)``, ``rotation_y`` the heading about the camera's y axis
(0 = heading along +x of the camera; the heading vector is ``(cos ry, 0, -sin ry)``).

All functions take numpy arrays or torch tensors and return the same kind.
"""

from __future__ import annotations

import math

import numpy as np

from cod_core.geometry.array_namespace import Array, matrix_like, namespace, to_float
from cod_core.geometry.calibration import Calibration

#: Corner signs (8, 3) of a box, ±1 per axis, in the order of :func:`box_corners`: the bottom face
#: (z = -dz/2) counter-clockwise starting front-left, then the top face.
CORNER_SIGNS = np.array(
    [
        [1, 1, -1],
        [1, -1, -1],
        [-1, -1, -1],
        [-1, 1, -1],
        [1, 1, 1],
        [1, -1, 1],
        [-1, -1, 1],
        [-1, 1, 1],
    ],
    dtype=np.float64,
)
CORNER_SIGNS.setflags(write=False)

#: The 12 edges of a box as pairs of corner indices into :func:`box_corners` output.
BOX_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


def box_corners(boxes: Array) -> Array:
    """Corners of LiDAR boxes.

    Args:
        boxes: (N, 7) ``(x, y, z, dx, dy, dz, yaw)`` in the LiDAR frame.

    Returns:
        (N, 8, 3) corners in the LiDAR frame; corners 0–3 the bottom face, 4–7 the top face,
        corners 0, 1, 4, 5 at the front (+heading).
    """
    xp = namespace(boxes)
    boxes = to_float(boxes)
    signs = matrix_like(CORNER_SIGNS * 0.5, boxes)
    local = boxes[:, None, 3:6] * signs[None]  # (N, 8, 3)
    cos, sin = xp.cos(boxes[:, 6]), xp.sin(boxes[:, 6])
    x = local[..., 0] * cos[:, None] - local[..., 1] * sin[:, None]
    y = local[..., 0] * sin[:, None] + local[..., 1] * cos[:, None]
    rotated = xp.stack([x, y, local[..., 2]], axis=-1)
    return rotated + boxes[:, None, 0:3]


def transform_points(points: Array, matrix: np.ndarray) -> Array:
    """Apply a (4, 4) homogeneous transform to points (..., 3)."""
    m = matrix_like(matrix, to_float(points))
    points = to_float(points)
    return points @ m[:3, :3].T + m[:3, 3]


def _heading_directions(rect_to_velo_rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # LiDAR-frame images of the camera x and z axes (columns 0 and 2 of the rect → LiDAR rotation).
    return rect_to_velo_rotation[:, 0], rect_to_velo_rotation[:, 2]


def camera_to_lidar_boxes(
    location: Array, dimensions: Array, rotation_y: Array, calib: Calibration
) -> Array:
    """KITTI camera labels → LiDAR boxes.

    Args:
        location: (N, 3) bottom centre in the rectified camera frame.
        dimensions: (N, 3) ``(h, w, l)``.
        rotation_y: (N,) heading about the camera y axis.
        calib: the frame's calibration.

    Returns:
        (N, 7) LiDAR boxes. The yaw is the direction of the camera-frame heading vector carried
        into the LiDAR frame and projected onto its ground plane (exact for any extrinsic, not
        only for KITTI's near-axis-aligned one).
    """
    xp = namespace(location)
    location, dimensions, rotation_y = (
        to_float(location),
        to_float(dimensions),
        to_float(rotation_y),
    )
    rect_to_velo = calib.rect_to_velo
    bottom = transform_points(location, rect_to_velo)
    h, w, l = dimensions[:, 0], dimensions[:, 1], dimensions[:, 2]
    centre_z = bottom[:, 2] + h / 2
    heading_cam = xp.stack(
        [xp.cos(rotation_y), xp.zeros_like(rotation_y), -xp.sin(rotation_y)], axis=-1
    )
    heading = heading_cam @ matrix_like(rect_to_velo[:3, :3], heading_cam).T
    yaw = xp.arctan2(heading[:, 1], heading[:, 0])
    return xp.stack([bottom[:, 0], bottom[:, 1], centre_z, l, w, h, yaw], axis=-1)


def lidar_to_camera_boxes(boxes: Array, calib: Calibration) -> tuple[Array, Array, Array]:
    """LiDAR boxes → KITTI camera labels; the exact inverse of :func:`camera_to_lidar_boxes`.

    Args:
        boxes: (N, 7) LiDAR boxes.

    Returns:
        ``(location (N, 3), dimensions (N, 3) as (h, w, l), rotation_y (N,))`` in the rectified
        camera frame. ``rotation_y`` is the heading in the camera x–z plane whose LiDAR ground
        projection is the box's yaw, wrapped to (-π, π].
    """
    xp = namespace(boxes)
    boxes = to_float(boxes)
    bottom_lidar = xp.stack([boxes[:, 0], boxes[:, 1], boxes[:, 2] - boxes[:, 5] / 2], axis=-1)
    location = transform_points(bottom_lidar, calib.velo_to_rect)
    # Camera heading (cos r, 0, -sin r) maps to LiDAR  cos r * a - sin r * b  with a, b the LiDAR
    # images of camera x and z. Its ground projection is parallel to (cos yaw, sin yaw) when
    # tan r = (a_x s - a_y c) / (b_x s - b_y c); the sign is fixed so that it points the same way.
    a, b = _heading_directions(calib.rect_to_velo[:3, :3])
    c, s = xp.cos(boxes[:, 6]), xp.sin(boxes[:, 6])
    ry = xp.arctan2(a[0] * s - a[1] * c, b[0] * s - b[1] * c)
    vx = xp.cos(ry) * a[0] - xp.sin(ry) * b[0]
    vy = xp.cos(ry) * a[1] - xp.sin(ry) * b[1]
    ry = xp.where(vx * c + vy * s < 0, ry + math.pi, ry)
    ry = wrap_angle(ry)
    dimensions = xp.stack([boxes[:, 5], boxes[:, 4], boxes[:, 3]], axis=-1)
    return location, dimensions, ry


def wrap_angle(angle: Array) -> Array:
    """Angles wrapped to (-π, π]."""
    xp = namespace(angle)
    wrapped = xp.remainder(angle + math.pi, 2 * math.pi) - math.pi
    return xp.where(wrapped <= -math.pi, wrapped + 2 * math.pi, wrapped)


def observation_angle(location: Array, rotation_y: Array) -> Array:
    """KITTI ``alpha``: the observation angle ``ry - atan2(x, z)`` of camera-frame boxes."""
    xp = namespace(location)
    return wrap_angle(to_float(rotation_y) - xp.arctan2(location[:, 0], location[:, 2]))


def points_in_boxes(points: Array, boxes: Array) -> Array:
    """Which points lie inside which LiDAR boxes.

    Args:
        points: (P, ≥3) LiDAR points.
        boxes: (N, 7) LiDAR boxes.

    Returns:
        (N, P) boolean mask.
    """
    xp = namespace(points)
    pts = to_float(points[:, :3])
    boxes = to_float(boxes)
    rel = pts[None, :, :] - boxes[:, None, 0:3]
    cos, sin = xp.cos(boxes[:, 6])[:, None], xp.sin(boxes[:, 6])[:, None]
    local_x = rel[..., 0] * cos + rel[..., 1] * sin
    local_y = -rel[..., 0] * sin + rel[..., 1] * cos
    return (
        (xp.abs(local_x) <= boxes[:, None, 3] / 2)
        & (xp.abs(local_y) <= boxes[:, None, 4] / 2)
        & (xp.abs(rel[..., 2]) <= boxes[:, None, 5] / 2)
    )
