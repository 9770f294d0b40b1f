"""Points and boxes LiDAR → rectified camera → image, and the 2D box of a 3D box.

All functions take numpy arrays or torch tensors and return the same kind.
"""

from __future__ import annotations

from cod_core.geometry.array_namespace import Array, matrix_like, namespace, to_float
from cod_core.geometry.boxes import BOX_EDGES, box_corners, transform_points
from cod_core.geometry.calibration import Calibration

#: Points nearer than this to the camera plane (metres, rectified z) are "behind" the camera.
NEAR_PLANE = 0.1


def lidar_to_rect(points: Array, calib: Calibration) -> Array:
    """(..., 3) LiDAR points → (..., 3) rectified camera frame."""
    return transform_points(points[..., :3], calib.velo_to_rect)


def rect_to_lidar(points: Array, calib: Calibration) -> Array:
    """(..., 3) rectified camera points → (..., 3) LiDAR frame."""
    return transform_points(points[..., :3], calib.rect_to_velo)


def rect_to_image(points_rect: Array, calib: Calibration) -> tuple[Array, Array]:
    """Project rectified-camera points (..., 3) with ``P2``.

    Returns:
        ``(uv (..., 2) pixels, depth (..., ))``; ``uv`` is meaningless where ``depth <= 0``.
    """
    xp = namespace(points_rect)
    points_rect = to_float(points_rect)
    P = matrix_like(calib.P2, points_rect)
    homogeneous = points_rect @ P[:, :3].T + P[:, 3]
    depth = homogeneous[..., 2]
    safe = xp.where(xp.abs(depth) < 1e-9, xp.ones_like(depth) * 1e-9, depth)
    return homogeneous[..., :2] / safe[..., None], depth


def lidar_to_image(points: Array, calib: Calibration) -> tuple[Array, Array]:
    """LiDAR points (..., ≥3) → ``(uv (..., 2), depth (..., ))`` through ``calib``."""
    return rect_to_image(lidar_to_rect(points, calib), calib)


def points_in_image(points: Array, calib: Calibration, image_size: tuple[int, int]) -> Array:
    """Boolean mask (N,) of LiDAR points in front of the camera and inside the image."""
    uv, depth = lidar_to_image(points, calib)
    h, w = image_size
    return (
        (depth > NEAR_PLANE) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    )


def boxes3d_to_boxes2d(
    boxes: Array, calib: Calibration, image_size: tuple[int, int] | None = None
) -> tuple[Array, Array]:
    """The 2D box of each LiDAR box: min/max of its projected corners, clipped to the image.

    A box partly behind the camera is cut by the near plane ``z_rect = NEAR_PLANE`` first: its
    edges that cross the plane are clipped there, so corners behind the camera are never
    projected (which would mirror them through the image centre).

    Args:
        boxes: (N, 7) LiDAR boxes.
        calib: calibration used for the projection (possibly a noisy one).
        image_size: ``(height, width)``; defaults to ``calib.image_size``.

    Returns:
        ``(boxes2d (N, 4) as (x1, y1, x2, y2) pixels, valid (N,) bool)``. ``valid`` is False for
        a box wholly behind the camera or wholly outside the image; its row is zeros.
    """
    xp = namespace(boxes)
    boxes = to_float(boxes)
    size = image_size if image_size is not None else calib.image_size
    if size is None:
        raise ValueError("boxes3d_to_boxes2d needs image_size or a calibration with image_size")
    h, w = size
    corners = lidar_to_rect(box_corners(boxes), calib)  # (N, 8, 3)
    start, end = corners[:, BOX_EDGES[:, 0]], corners[:, BOX_EDGES[:, 1]]  # (N, 12, 3)
    z0, z1 = start[..., 2], end[..., 2]
    crosses = (z0 - NEAR_PLANE) * (z1 - NEAR_PLANE) < 0
    denom = xp.where(crosses, z1 - z0, xp.ones_like(z0))
    t = xp.where(crosses, (NEAR_PLANE - z0) / denom, xp.zeros_like(z0))
    cut = start + t[..., None] * (end - start)  # (N, 12, 3) points on the near plane
    candidates = xp.concatenate([corners, cut], axis=1)  # (N, 20, 3)
    keep = xp.concatenate([corners[..., 2] >= NEAR_PLANE, crosses], axis=1)
    uv, _ = rect_to_image(candidates, calib)
    big = 1e12
    u_min = xp.amin(xp.where(keep, uv[..., 0], big), axis=1)
    v_min = xp.amin(xp.where(keep, uv[..., 1], big), axis=1)
    u_max = xp.amax(xp.where(keep, uv[..., 0], -big), axis=1)
    v_max = xp.amax(xp.where(keep, uv[..., 1], -big), axis=1)
    x1, x2 = xp.clip(u_min, 0, w - 1), xp.clip(u_max, 0, w - 1)
    y1, y2 = xp.clip(v_min, 0, h - 1), xp.clip(v_max, 0, h - 1)
    valid = xp.any(keep, axis=1) & (x2 > x1) & (y2 > y1)
    out = xp.stack([x1, y1, x2, y2], axis=-1)
    out = xp.where(valid[:, None], out, xp.zeros_like(out))
    return out, valid
