"""Frames and detections as KITTI objects: exact label values, DontCare regions, and in-memory
evaluation equal to evaluation from the written files."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from cod_core.engine.result_files import write_label_frame, write_result_frame
from cod_core.kitti_objects import (
    as_written,
    detections_to_kitti,
    exact_float64,
    frame_to_kitti,
    image_only_to_kitti,
)
from cod_core.plugins import get_dataset
from cod_core.structures import ConsistentDetections, Detections2D, Detections3D
from cod_core.testing import toy_frames
from cod_eval import evaluate_cp, evaluate_cp_frames, evaluate_kitti, evaluate_kitti_frames
from cod_eval.kitti_classes import MAX_TRUNCATION
from cod_eval.kitti_format import read_kitti_file

MODERATE = 1


def test_float32_label_values_come_back_as_their_decimals():
    values = np.array([0.3, 0.15, 0.5, 712.4, -1.0], dtype=np.float32)
    assert exact_float64(values).tolist() == [0.3, 0.15, 0.5, 712.4, -1.0]
    kept = np.array([0.30000001], dtype=np.float64)
    assert exact_float64(kept)[0] == kept[0]  # float64 is not rounded


def test_car_truncated_exactly_030_stays_moderate():
    frame = toy_frames(1, seed=0, class_names=("Car",), objects_per_frame=(1, 1))[0]
    ann = replace(frame.annotations, truncation=np.array([0.3], np.float32))
    objects = frame_to_kitti(replace(frame, annotations=ann))
    assert objects.truncation[0] == 0.3
    assert objects.truncation[0] <= MAX_TRUNCATION[MODERATE]


def test_dontcare_regions_are_kept():
    frame = toy_frames(1, seed=0, class_names=("Car",), objects_per_frame=(2, 2))[0]
    regions = np.array([[10.5, 20.25, 60.0, 80.75], [100.0, 110.0, 130.0, 150.0]], np.float32)
    ann = replace(frame.annotations, dontcare_boxes2d=regions)
    objects = frame_to_kitti(replace(frame, annotations=ann))
    assert objects.names.tolist() == ["Car", "Car", "DontCare", "DontCare"]
    np.testing.assert_array_equal(objects.bbox[2:], regions.astype(np.float64))
    assert (objects.location[2:] == -1000).all() and (objects.rotation_y[2:] == -10).all()
    assert (objects.dimensions[2:] == -1).all() and (objects.alpha[2:] == -10).all()


def test_real_kitti_labels_read_back_as_the_label_files(kitti_samples):
    dataset = get_dataset("kitti").build(kitti_samples, "all")
    assert len(dataset) == 6
    for frame in dataset:
        ours = as_written(frame_to_kitti(frame))
        label = read_kitti_file(kitti_samples / "training" / "label_2" / f"{frame.frame_id}.txt",
                                kind="label")  # fmt: skip
        order = np.argsort(label.names == "DontCare", kind="stable")  # DontCare last, like ours
        assert ours.names.tolist() == label.names[order].tolist()
        for field in ("truncation", "occlusion", "alpha", "bbox"):
            np.testing.assert_array_equal(getattr(ours, field), getattr(label, field)[order])
        for field in ("dimensions", "location", "rotation_y"):  # through the LiDAR frame
            np.testing.assert_allclose(
                getattr(ours, field), getattr(label, field)[order], atol=0.0101
            )


def _noisy_detections(frame, rng: np.random.Generator) -> ConsistentDetections:
    """The frame's training-class objects moved by ~0.2 m / 3 px, plus two false positives."""
    ann = frame.annotations
    keep = np.asarray(ann.labels) >= 0
    boxes = np.asarray(ann.boxes3d, np.float64)[keep]
    boxes2d = np.asarray(ann.boxes2d, np.float64)[keep]
    labels = np.asarray(ann.labels)[keep]
    boxes = boxes + np.concatenate([rng.normal(0, 0.2, (len(boxes), 3)),
                                    rng.normal(0, 0.05, (len(boxes), 4))], axis=1)  # fmt: skip
    boxes2d = boxes2d + rng.normal(0, 3.0, boxes2d.shape)
    fp = np.array([[15.0, 3.0, -1.0, 4.0, 1.7, 1.5, 0.3], [25.0, -4.0, -1.0, 4.2, 1.6, 1.5, 1.2]])
    fp2d = np.array([[300.0, 150.0, 380.0, 210.0], [700.0, 160.0, 760.0, 200.0]])
    k = len(boxes) + 2
    return ConsistentDetections(
        boxes3d=torch.from_numpy(np.concatenate([boxes, fp])).float(),
        boxes2d=torch.from_numpy(np.concatenate([boxes2d, fp2d])).float(),
        scores=torch.from_numpy(rng.uniform(0.05, 1.0, k)).float(),
        labels=torch.from_numpy(np.concatenate([labels, [0, 0]])).long(),
        ids=torch.arange(k),
        image_only=Detections2D(
            boxes=torch.tensor([[5.0, 6.0, 50.0, 60.0]]),
            scores=torch.tensor([0.5]),
            labels=torch.tensor([0]),
        ),
    )


def test_in_memory_evaluation_equals_evaluation_of_the_written_files(tmp_path):
    synthetic = pytest.importorskip("cod_datasets.synthetic")
    root = tmp_path / "synthetic"
    synthetic.write_synthetic_dataset(out_dir=root, format="kitti", frames=6, seed=3,
                                      split={"train": 6})  # fmt: skip
    frames = list(get_dataset("kitti").build(root, "train"))
    classes = ("Car", "Pedestrian", "Cyclist")
    rng = np.random.default_rng(0)
    out = tmp_path / "out"
    gt_mem, dt_mem = [], []
    for frame in frames:
        detections = _noisy_detections(frame, rng)
        write_result_frame(out, frame, detections, classes)
        write_label_frame(out, frame)
        gt_mem.append(as_written(frame_to_kitti(frame)))
        dt_mem.append(as_written(detections_to_kitti(detections, frame, classes)))
    assert sum(len(d) for d in dt_mem) > 2 * len(frames)
    for gt_dir in (root / "training" / "label_2", out / "label_2"):  # dataset's files, ours
        from_files = evaluate_kitti(gt_dir, out, classes=classes).to_dict()
        in_memory = evaluate_kitti_frames(gt_mem, dt_mem, classes=classes).to_dict()
        assert from_files["kitti"] == in_memory["kitti"]
        assert from_files["kitti"]["Car"]["3d"]["R40"][MODERATE] > 0
        cp_files = evaluate_cp(gt_dir, out, classes=classes).to_dict()["cp"]
        assert cp_files == evaluate_cp_frames(gt_mem, dt_mem, classes=classes).to_dict()["cp"]
    lines = (out / "data" / f"{frames[0].frame_id}.txt").read_text().splitlines()
    assert lines and all(len(line.split()) == 16 for line in lines)
    image_only = (out / "image_only" / f"{frames[0].frame_id}.txt").read_text().split()
    assert image_only[0] == "Car" and image_only[11:14] == ["-1000.00"] * 3


def test_bare_3d_detections_get_projected_boxes_and_drop_outside_ones():
    frame = toy_frames(1, seed=2, class_names=("Car",), objects_per_frame=(2, 2))[0]
    boxes = torch.from_numpy(np.asarray(frame.annotations.boxes3d)).float()
    behind = torch.tensor([[-20.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0]])
    detections = Detections3D(boxes=torch.cat([boxes, behind]), scores=torch.ones(3),
                              labels=torch.zeros(3, dtype=torch.long))  # fmt: skip
    objects = detections_to_kitti(detections, frame, ("Car",))
    assert len(objects) == 2
    np.testing.assert_allclose(objects.bbox, np.asarray(frame.annotations.boxes2d), atol=1e-3)
    assert (objects.truncation == -1).all() and (objects.occlusion == -1).all()


def test_labels_outside_the_class_list_are_an_error():
    with pytest.raises(ValueError, match="class list"):
        image_only_to_kitti(
            Detections2D(boxes=torch.zeros(1, 4), scores=torch.ones(1), labels=torch.tensor([3])),
            "000000",
            ("Car",),
        )


def test_a_tilted_camera_writes_boxes_in_the_gravity_aligned_frame():
    from cod_core.geometry import camera_to_lidar_boxes, rotation_from_angles
    from cod_core.kitti_objects import MAX_CAMERA_TILT, box_calibration, camera_tilt

    frame = toy_frames(1, seed=4, class_names=("Car",), objects_per_frame=(4, 4))[0]
    assert camera_tilt(frame.calib) < MAX_CAMERA_TILT  # KITTI-like: written as it is
    assert box_calibration(frame.calib) is frame.calib
    pitch = rotation_from_angles(np.array([np.deg2rad(25.0), 0.0, 0.0]))  # looking down
    tr = frame.calib.Tr_velo_to_cam
    tilted = frame.calib.with_tr_velo_to_cam(np.concatenate([pitch @ tr[:, :3],
                                                             (pitch @ tr[:, 3])[:, None]], 1))  # fmt: skip
    assert camera_tilt(tilted) == pytest.approx(np.deg2rad(25.0), abs=1e-3)
    objects = frame_to_kitti(replace(frame, calib=tilted, calib_used=tilted))
    centre = -tilted.Tr_velo_to_cam[:, :3].T @ tilted.Tr_velo_to_cam[:, 3]  # camera in LiDAR
    ground = float(
        np.asarray(frame.annotations.boxes3d)[0, 2] - frame.annotations.boxes3d[0, 5] / 2
    )
    np.testing.assert_allclose(objects.location[:, 1], centre[2] - ground, atol=1e-4)  # y: height
    back = camera_to_lidar_boxes(objects.location, objects.dimensions, objects.rotation_y,
                                 box_calibration(tilted))  # fmt: skip
    np.testing.assert_allclose(back, np.asarray(frame.annotations.boxes3d, np.float64), atol=1e-4)


def test_as_written_keeps_an_inverted_box_as_the_devkit_scores_it() -> None:
    """cod-eval's file readers refuse an inverted 2D box in a user's file; our own in-memory
    objects round-trip through the same text with it kept (a plugin dataset may hold one),
    and score as the devkit would, never failing on a pseudo-path like ``<000007>``."""
    from cod_eval import KittiObjects

    box = np.array([[120.0, 50.0, 100.0, 90.0]])  # x1 > x2
    objects = KittiObjects(frame_id="000007", names=np.array(["Car"]), truncation=np.zeros(1),
                           occlusion=np.zeros(1, dtype=np.int64), alpha=np.zeros(1), bbox=box,
                           dimensions=np.ones((1, 3)), location=np.array([[1.0, 1.0, 10.0]]),
                           rotation_y=np.zeros(1))  # fmt: skip
    again = as_written(objects)
    np.testing.assert_allclose(again.bbox, box)
