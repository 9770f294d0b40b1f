"""Geometry against the six real KITTI frames in ../shared/data/kitti_samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cod_core.geometry import (
    Calibration,
    boxes3d_to_boxes2d,
    camera_to_lidar_boxes,
    lidar_to_camera_boxes,
    points_in_boxes,
    wrap_angle,
)

FRAME_IDS = [f"{i:06d}" for i in range(6)]
# Real PNG sizes (SOURCES.md): 000000 is 1224×370, the rest 1242×375.
IMAGE_SIZES = {"000000": (370, 1224)}


def _labels(path: Path) -> dict[str, np.ndarray]:
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r[0] != "DontCare"]
    values = np.array([[float(v) for v in r[1:15]] for r in rows]).reshape(-1, 14)
    return {
        "names": np.array([r[0] for r in rows]),
        "bbox": values[:, 3:7],
        "dims": values[:, 7:10],
        "loc": values[:, 10:13],
        "ry": values[:, 13],
    }


def _frame(kitti_samples: Path, frame_id: str) -> tuple[Calibration, dict[str, np.ndarray]]:
    root = kitti_samples / "training"
    calib = Calibration.from_kitti_file(
        root / "calib" / f"{frame_id}.txt", image_size=IMAGE_SIZES.get(frame_id, (375, 1242))
    )
    return calib, _labels(root / "label_2" / f"{frame_id}.txt")


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x1, y1 = np.maximum(a[:, 0], b[:, 0]), np.maximum(a[:, 1], b[:, 1])
    x2, y2 = np.minimum(a[:, 2], b[:, 2]), np.minimum(a[:, 3], b[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def test_projected_boxes_match_label_boxes(kitti_samples: Path) -> None:
    ious = []
    for frame_id in FRAME_IDS:
        calib, labels = _frame(kitti_samples, frame_id)
        boxes = camera_to_lidar_boxes(labels["loc"], labels["dims"], labels["ry"], calib)
        projected, valid = boxes3d_to_boxes2d(boxes, calib)
        assert valid.all(), frame_id
        frame_ious = _iou(projected, labels["bbox"])
        assert (frame_ious >= 0.8).all(), (frame_id, frame_ious)
        ious.extend(frame_ious)
    assert len(ious) == 10
    assert np.mean(ious) >= 0.9


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_label_lidar_round_trip(kitti_samples: Path, frame_id: str) -> None:
    calib, labels = _frame(kitti_samples, frame_id)
    boxes = camera_to_lidar_boxes(labels["loc"], labels["dims"], labels["ry"], calib)
    loc, dims, ry = lidar_to_camera_boxes(boxes, calib)
    np.testing.assert_allclose(loc, labels["loc"], atol=1e-5)
    np.testing.assert_allclose(dims, labels["dims"], atol=1e-5)
    assert np.abs(wrap_angle(ry - labels["ry"])).max() < 1e-5


def test_near_objects_contain_lidar_points(kitti_samples: Path) -> None:
    checked = 0
    for frame_id in FRAME_IDS:
        calib, labels = _frame(kitti_samples, frame_id)
        boxes = camera_to_lidar_boxes(labels["loc"], labels["dims"], labels["ry"], calib)
        points = np.fromfile(
            kitti_samples / "training" / "velodyne" / f"{frame_id}.bin", dtype=np.float32
        ).reshape(-1, 4)
        inside = points_in_boxes(points, boxes).sum(axis=1)
        near = np.hypot(boxes[:, 0], boxes[:, 1]) < 30
        assert (inside[near] > 0).all(), (frame_id, inside, near)
        checked += int(near.sum())
    assert checked >= 4  # the six frames hold four objects nearer than 30 m


def test_numpy_and_torch_agree(kitti_samples: Path) -> None:
    calib, labels = _frame(kitti_samples, "000001")
    boxes = camera_to_lidar_boxes(labels["loc"], labels["dims"], labels["ry"], calib)
    boxes_t = camera_to_lidar_boxes(
        torch.tensor(labels["loc"]), torch.tensor(labels["dims"]), torch.tensor(labels["ry"]), calib
    )
    np.testing.assert_allclose(boxes_t.numpy(), boxes, atol=1e-9)
    projected, _ = boxes3d_to_boxes2d(boxes, calib)
    projected_t, _ = boxes3d_to_boxes2d(boxes_t.float(), calib)
    np.testing.assert_allclose(projected_t.numpy(), projected, atol=1e-2)  # float32 pixels
    loc_t, _, ry_t = lidar_to_camera_boxes(boxes_t, calib)
    loc, _, ry = lidar_to_camera_boxes(boxes, calib)
    np.testing.assert_allclose(loc_t.numpy(), loc, atol=1e-9)
    np.testing.assert_allclose(ry_t.numpy(), ry, atol=1e-9)
