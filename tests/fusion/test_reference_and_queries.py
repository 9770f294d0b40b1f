"""Reference boxes through calib_used, validity, inference query selection."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from cod_core.fusion import FusionConfig
from cod_core.fusion.queries import inference_queries, top_detections
from cod_core.fusion.reference import FILLER_BOX, input_pixel_boxes, reference_boxes
from cod_core.geometry import CalibrationNoise
from cod_core.structures import Detections3D, collate
from cod_core.testing import toy_frames

from .conftest import INPUT_SIZE


def test_corner_reference_is_the_label_box_in_normalized_input_coordinates(toy_batch) -> None:
    ann = toy_batch.targets[0]
    ref, valid = reference_boxes(ann.boxes3d, toy_batch, 0)
    assert valid.all()
    h, w = INPUT_SIZE
    scale = float(toy_batch.image_scale[0])
    x1, y1, x2, y2 = (ann.boxes2d * scale).unbind(-1)  # toy labels are the projected corners
    expected = torch.stack([(x1 + x2) / 2 / w, (y1 + y2) / 2 / h, (x2 - x1) / w, (y2 - y1) / h], 1)
    torch.testing.assert_close(ref, expected, atol=1e-4, rtol=0)


def test_bottom_centre_reference_is_a_fixed_square_on_the_projected_bottom(toy_batch) -> None:
    boxes = toy_batch.targets[0].boxes3d
    ref, valid = reference_boxes(boxes, toy_batch, 0, mode="bottom_centre", size=0.1)
    inside = (ref[:, 0] > 0.05) & (ref[:, 0] < 0.95) & (ref[:, 1] > 0.05) & (ref[:, 1] < 0.95)
    assert valid.all()
    torch.testing.assert_close(ref[inside, 2:], torch.full((int(inside.sum()), 2), 0.1))
    pixels, _ = input_pixel_boxes(boxes, toy_batch, 0, mode="corners")
    # the bottom centre lies inside the corner box, in its lower half
    cy = ref[:, 1] * INPUT_SIZE[0]
    assert ((cy >= (pixels[:, 1] + pixels[:, 3]) / 2 - 1) & (cy <= pixels[:, 3] + 1)).all()


def test_boxes_behind_or_beside_the_camera_and_missing_calibration_are_invalid(toy_batch) -> None:
    boxes = torch.tensor(
        [
            [-10.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0],  # behind the camera
            [5.0, 40.0, -1.0, 4.0, 1.6, 1.5, 0.0],  # far to the left, outside the image
            [15.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0],  # straight ahead
        ]
    )
    for mode in ("corners", "bottom_centre"):
        ref, valid = reference_boxes(boxes, toy_batch, 0, mode=mode)
        assert valid.tolist() == [False, False, True]
        assert torch.isfinite(ref).all()
        torch.testing.assert_close(ref[:2], torch.tensor([FILLER_BOX] * 2))
    no_calib = dataclasses.replace(toy_batch, calib_used=[None, None])
    ref, valid = reference_boxes(boxes, no_calib, 0)
    assert not valid.any() and torch.isfinite(ref).all()


def test_references_follow_calib_used_not_the_true_calibration() -> None:
    frames = toy_frames(1, seed=2, with_images=True, objects_per_frame=(3, 3))
    noise = CalibrationNoise(rotation_std=(0.02,) * 3, translation_std=(0.1,) * 3, seed=1)
    noisy = [dataclasses.replace(f, calib_used=noise.apply(f.calib, f.frame_id)) for f in frames]
    clean, shifted = collate(frames, INPUT_SIZE), collate(noisy, INPUT_SIZE)
    boxes = clean.targets[0].boxes3d
    ref_clean, _ = reference_boxes(boxes, clean, 0)
    ref_noisy, _ = reference_boxes(boxes, shifted, 0)
    assert float((ref_clean - ref_noisy).abs().max()) > 1e-3


def test_inference_takes_every_detection_above_threshold_highest_first(toy_batch) -> None:
    det = Detections3D(
        boxes=torch.tensor([[15.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0]]).repeat(5, 1),
        scores=torch.tensor([0.05, 0.9, 0.3, 0.7, 0.2]),
        labels=torch.zeros(5, dtype=torch.int64),
    )
    assert top_detections(det, threshold=0.1, limit=3).tolist() == [1, 3, 2]
    config = FusionConfig(score_threshold=0.1, max_lidar_queries=3)
    queries = inference_queries([det, Detections3D.empty()], toy_batch, config)
    assert queries.source[0].tolist() == [1, 3, 2]
    assert queries.valid[0].all() and not queries.valid[1].any()
    np.testing.assert_allclose(queries.scores[0].numpy(), [0.9, 0.7, 0.3])
