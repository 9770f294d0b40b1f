"""Projection edge cases: boxes partly or wholly behind the camera, and outside the image."""

from __future__ import annotations

import numpy as np
import torch

from cod_core.geometry import box_corners, boxes3d_to_boxes2d, lidar_to_image
from cod_core.toy_data import kitti_like_calibration


def test_box_straddling_the_camera_is_not_mirrored() -> None:
    calib = kitti_like_calibration()
    # A long truck beside the car, from 3 m behind the sensor to 5 m ahead, 3 m to the left.
    box = np.array([[1.0, 3.0, -0.5, 8.0, 2.5, 3.0, 0.0]])
    boxes2d, valid = boxes3d_to_boxes2d(box, calib)
    assert valid[0]
    # Its visible part is on the left of the image and reaches the left border (x1 = 0).
    x1, _, x2, _ = boxes2d[0]
    assert x1 == 0.0
    assert x2 < calib.P2[0, 2]  # never crosses to the right of the principal point
    # Projecting all corners naively would mirror the rear corners to the right side.
    uv, depth = lidar_to_image(box_corners(box)[0], calib)
    assert (depth < 0).any() and (uv[depth < 0, 0] > calib.P2[0, 2]).any()


def test_box_behind_camera_is_invalid() -> None:
    calib = kitti_like_calibration()
    boxes2d, valid = boxes3d_to_boxes2d(np.array([[-10.0, 0.0, -0.8, 4.0, 1.6, 1.5, 0.3]]), calib)
    assert not valid[0]
    assert np.all(boxes2d[0] == 0)


def test_box_outside_the_image_is_invalid_and_inside_is_clipped() -> None:
    calib = kitti_like_calibration()
    boxes = torch.tensor(
        [[10.0, 40.0, -0.8, 4.0, 1.6, 1.5, 0.0], [6.0, 4.5, -0.8, 4.0, 1.6, 1.5, 0.0]]
    )
    boxes2d, valid = boxes3d_to_boxes2d(boxes, calib)
    assert valid.tolist() == [False, True]
    h, w = calib.image_size
    assert boxes2d[1, 0] == 0 and 0 < boxes2d[1, 2] <= w - 1 and boxes2d[1, 3] <= h - 1
