"""The projection and matching baselines."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cod_core.fusion.baselines import match_boxes_by_iou, matching, projection
from cod_core.geometry import CalibrationNoise
from cod_core.structures import Detections2D, Detections3D, collate


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x1, y1 = np.maximum(a[:, 0], b[:, 0]), np.maximum(a[:, 1], b[:, 1])
    x2, y2 = np.minimum(a[:, 2], b[:, 2]), np.minimum(a[:, 3], b[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def _truth_as_detections(batch) -> list[Detections3D]:
    return [
        Detections3D(
            boxes=t.boxes3d.clone(),
            scores=torch.ones(len(t.labels)),
            labels=t.labels.clamp(min=0),
        )
        for t in batch.targets
    ]


def test_projection_of_true_boxes_reproduces_the_real_kitti_label_boxes(kitti_samples) -> None:
    kitti = pytest.importorskip("cod_datasets.kitti")
    frames = list(kitti.KittiDataset(kitti_samples, "train"))
    assert len(frames) == 6
    batch = collate(frames, None)
    results = projection(_truth_as_detections(batch), batch)
    ious = []
    for result, frame in zip(results, frames):
        labels = np.asarray(frame.annotations.boxes2d)
        assert len(result) == len(labels), frame.frame_id  # every labelled object projects
        assert result.ids.tolist() == list(range(len(labels)))
        frame_ious = _iou(result.boxes2d.numpy().astype(np.float64), labels)
        assert (frame_ious >= 0.8).all(), (frame.frame_id, frame_ious)
        ious.extend(frame_ious)
    assert len(ious) == 10 and np.mean(ious) >= 0.9


def test_projection_uses_calib_used_and_drops_boxes_outside_the_image(toy_batch) -> None:
    dets = _truth_as_detections(toy_batch)
    outside = torch.tensor([[-15.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0]])
    dets[0] = Detections3D(
        boxes=torch.cat([outside, dets[0].boxes]),
        scores=torch.cat([torch.tensor([0.5]), dets[0].scores]),
        labels=torch.cat([torch.tensor([0]), dets[0].labels]),
    )
    result = projection(dets, toy_batch)[0]
    assert result.ids.tolist() == list(range(1, len(dets[0])))  # row 0 dropped, ids kept
    torch.testing.assert_close(result.boxes2d, toy_batch.targets[0].boxes2d, atol=1e-3, rtol=0)
    noise = CalibrationNoise(rotation_std=(0.02,) * 3, translation_std=(0.1,) * 3, seed=0)
    noisy = dataclasses.replace(
        toy_batch, calib_used=[noise.apply(c, "x") for c in toy_batch.calib]
    )
    moved = projection(dets, noisy)[0]
    assert float((moved.boxes2d - result.boxes2d).abs().max()) > 2.0


def test_match_boxes_by_iou_hand_case() -> None:
    a = torch.tensor([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10]], dtype=torch.float32)
    b = torch.tensor(
        [[21, 0, 31, 10], [1, 0, 11, 10], [60, 0, 70, 10], [40, 0, 50, 10]], dtype=torch.float32
    )
    labels_a = torch.tensor([0, 0, 1])
    labels_b = torch.tensor([0, 0, 0, 0])  # the last b box has the wrong class for a[2]
    ia, ib = match_boxes_by_iou(a, labels_a, b, labels_b, iou_threshold=0.5)
    assert sorted(zip(ia.tolist(), ib.tolist())) == [(0, 1), (1, 0)]


def test_matching_takes_the_image_box_when_paired_and_keeps_the_projection_otherwise(
    toy_batch,
) -> None:
    dets = _truth_as_detections(toy_batch)
    projected = projection(dets, toy_batch)
    image = []
    for p in projected:
        boxes = p.boxes2d.clone()
        boxes[0] += torch.tensor([3.0, 2.0, 3.0, 2.0])  # a nearby image box: paired
        boxes[1] += torch.tensor([400.0, 0.0, 400.0, 0.0])  # far away: not paired, image-only
        image.append(
            Detections2D(boxes=boxes[:2], scores=torch.tensor([0.9, 0.8]), labels=p.labels[:2])
        )
    result = matching(dets, image, toy_batch, iou_threshold=0.5)
    for r, p, img in zip(result, projected, image):
        torch.testing.assert_close(r.boxes2d[0], img.boxes[0])
        torch.testing.assert_close(r.boxes2d[1:], p.boxes2d[1:])
        torch.testing.assert_close(r.boxes3d, p.boxes3d)
        assert len(r.image_only) == 1
        torch.testing.assert_close(r.image_only.boxes[0], img.boxes[1])
