"""Augmentation keeps every 3D box on the same image pixels (the property consistency training needs)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cod_core.geometry import CalibrationNoise, box_corners, lidar_to_image
from cod_datasets.augmentation import AugmentationConfig, PhotometricJitter, augment_frame
from cod_datasets.kitti import KittiDataset


@pytest.fixture(scope="module")
def frame(synthetic_kitti):
    noise = CalibrationNoise.isotropic(rotation_deg=0.5, translation_m=0.05, seed=1)
    return KittiDataset(synthetic_kitti, "train", calibration_noise=noise)[1]


# A mirror swaps each box's left and right corners.
_MIRRORED_CORNERS = [1, 0, 3, 2, 5, 4, 7, 6]


def _pixels(boxes, points, calib, mirrored=False):
    corners = box_corners(np.asarray(boxes, np.float64))
    if mirrored:
        corners = corners[:, _MIRRORED_CORNERS]
    corners = corners.reshape(-1, 3)
    return lidar_to_image(corners, calib)[0], lidar_to_image(
        np.asarray(points[:, :3], np.float64), calib
    )[0]


@pytest.mark.parametrize("rotate,scale,flip", list(itertools.product([False, True], repeat=3)))
def test_boxes_and_points_keep_their_pixels(frame, rotate, scale, flip):
    config = AugmentationConfig(
        rotation=0.6 if rotate else 0.0,
        scale=(0.9, 1.1) if scale else (1.0, 1.0),
        flip_prob=1.0 if flip else 0.0,
        photometric=None,
    )
    width = frame.image_size[1]
    for seed in range(3):
        out = augment_frame(frame, config, np.random.default_rng(seed))
        assert out.meta["augmentation"]["flip"] is flip
        if rotate:
            assert abs(out.meta["augmentation"]["rotation"]) > 0
        for calib_before, calib_after in (
            (frame.calib, out.calib),
            (frame.calib_used, out.calib_used),
        ):
            corners_before, points_before = _pixels(
                frame.annotations.boxes3d, frame.points, calib_before
            )
            corners_after, points_after = _pixels(
                out.annotations.boxes3d, out.points, calib_after, mirrored=flip
            )
            if flip:
                corners_before[:, 0] = width - 1 - corners_before[:, 0]
                points_before[:, 0] = width - 1 - points_before[:, 0]
            assert np.abs(corners_after - corners_before).max() < 1.0
            front = np.asarray(frame.points[:, 0]) > 2
            assert np.abs(points_after[front] - points_before[front]).max() < 1.0
        # 2D boxes follow the image; the image is mirrored pixel for pixel.
        boxes_before = np.asarray(frame.annotations.boxes2d).copy()
        if flip:
            boxes_before[:, [0, 2]] = width - 1 - boxes_before[:, [2, 0]]
            np.testing.assert_array_equal(out.image, frame.image[:, ::-1])
        else:
            np.testing.assert_array_equal(out.image, frame.image)
        np.testing.assert_allclose(out.annotations.boxes2d, boxes_before, atol=1e-4)


def test_photometric_jitter_changes_colours_only(frame):
    config = AugmentationConfig(
        rotation=0.0,
        scale=(1.0, 1.0),
        flip_prob=0.0,
        photometric=PhotometricJitter(brightness=0.3, contrast=0.3, saturation=0.3, hue_deg=6),
    )
    out = augment_frame(frame, config, np.random.default_rng(0))
    assert out.image.shape == frame.image.shape and not np.array_equal(out.image, frame.image)
    np.testing.assert_array_equal(out.points, frame.points)
    np.testing.assert_array_equal(out.calib.P2, frame.calib.P2)


def test_dataset_augments_reproducibly_per_epoch(synthetic_kitti):
    ds = KittiDataset(synthetic_kitti, "train", augment=AugmentationConfig(seed=3))
    a, b = ds[0], ds[0]
    np.testing.assert_array_equal(a.points, b.points)
    ds.set_epoch(1)
    assert a.meta["augmentation"] != ds[0].meta["augmentation"]
