"""Structures: Annotations, Frame, collate, detections."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cod_core.structures import Annotations, ConsistentDetections, Detections3D, Frame, collate
from cod_core.toy_data import kitti_like_calibration, toy_frames


def test_collate_resizes_keeping_aspect_and_maps_boxes_back() -> None:
    frames = toy_frames(2, seed=1, with_images=True)
    batch = collate(frames, image_size=(192, 640))
    assert batch.images.shape == (2, 3, 192, 640)
    assert batch.images.min() >= 0.0 and batch.images.max() <= 1.0
    scale = min(192 / 375, 640 / 1242)  # the height limits: 375 * 640 / 1242 = 193 > 192
    assert batch.image_scale.tolist() == pytest.approx([scale, scale])
    assert batch.original_sizes.tolist() == [[375, 1242], [375, 1242]]
    boxes = batch.targets[0].boxes2d
    back = batch.boxes_to_original_pixels(batch.boxes_to_input_pixels(boxes, 0), 0)
    torch.testing.assert_close(back, boxes)
    assert (
        batch.targets[0].boxes3d.dtype == torch.float32
        and batch.targets[0].labels.dtype == torch.int64
    )
    assert [p.shape[1] for p in batch.points] == [4, 4]


def test_collate_without_images_and_mixed_error() -> None:
    lidar_only = toy_frames(2, seed=2)
    assert collate(lidar_only, image_size=(192, 640)).images is None
    mixed = [toy_frames(1, with_images=True)[0], lidar_only[0]]
    with pytest.raises(ValueError, match="some frames have images"):
        collate(mixed, image_size=(192, 640))


def test_annotations_select_and_trainable() -> None:
    ann = toy_frames(1, seed=3, objects_per_frame=(4, 4))[0].annotations
    ann.labels[1] = -1
    assert len(ann.trainable) == 3 and ann.trainable.names == [
        n for i, n in enumerate(ann.names) if i != 1
    ]
    tensors = ann.to_tensors()
    assert len(tensors.select(tensors.labels >= 0)) == 3
    assert isinstance(tensors.to_numpy().boxes3d, np.ndarray)
    with pytest.raises(ValueError, match="boxes2d has 3 rows for 4 objects"):
        Annotations(**{**ann.__dict__, "boxes2d": ann.boxes2d[:3]})


def test_frame_validation() -> None:
    calib = kitti_like_calibration()
    with pytest.raises(ValueError, match=r"points must be \(N, 4\)"):
        Frame(frame_id="1", points=np.zeros((5, 3)), image=None, calib=calib)
    with pytest.raises(ValueError, match="uint8 RGB"):
        Frame(
            frame_id="1",
            points=np.zeros((0, 4)),
            image=np.zeros((4, 4, 3), np.float32),
            calib=calib,
        )
    empty = Frame(frame_id="1", points=np.zeros((0, 4)), image=None, calib=calib)
    assert empty.points.dtype == np.float32 and empty.calib_used is empty.calib


def test_detection_shapes_are_checked() -> None:
    assert len(Detections3D.empty()) == 0
    with pytest.raises(ValueError, match=r"Detections3D\.scores"):
        Detections3D(
            boxes=torch.zeros(3, 7), scores=torch.zeros(2), labels=torch.zeros(3, dtype=torch.long)
        )
    with pytest.raises(ValueError, match="unique"):
        ConsistentDetections(
            boxes3d=torch.zeros(2, 7),
            boxes2d=torch.zeros(2, 4),
            scores=torch.zeros(2),
            labels=torch.zeros(2, dtype=torch.long),
            ids=torch.zeros(2, dtype=torch.long),
        )


def test_lidar_only_frame_without_calibration() -> None:
    frame = Frame(frame_id="7", points=np.zeros((3, 4)), image=None, calib=None)
    assert frame.calib is None and frame.calib_used is None and frame.image_size is None
    batch = collate([frame], image_size=(192, 640))
    assert batch.images is None and batch.calib == [None]
    with pytest.raises(ValueError, match="needs a calibration"):
        Frame(
            frame_id="7", points=np.zeros((3, 4)), image=np.zeros((4, 4, 3), np.uint8), calib=None
        )
