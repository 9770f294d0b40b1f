"""The KITTI adapter on the six real training frames (shared/data/kitti_samples)."""

from __future__ import annotations

import numpy as np
import pytest

from cod_core.geometry import lidar_to_camera_boxes, points_in_boxes, points_in_image
from cod_core.structures import IGNORE_LABEL
from cod_datasets.kitti import KittiDataset


def _file_label_rows(path):
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if r[0] != "DontCare"], [r for r in rows if r[0] == "DontCare"]


def _file_matrix(path, key):
    for line in path.read_text().splitlines():
        if line.startswith(key + ":"):
            return np.array([float(v) for v in line.split()[1:]])
    raise AssertionError(f"{key} not in {path}")


def test_every_frame_reads_as_in_the_files(kitti_samples):
    ds = KittiDataset(kitti_samples, "train")
    assert ds.frame_ids == [f"{i:06d}" for i in range(6)]
    for frame in ds:
        folder = kitti_samples / "training"
        bin_path = folder / "velodyne" / f"{frame.frame_id}.bin"
        assert frame.points.shape == (bin_path.stat().st_size // 16, 4)
        raw = np.fromfile(bin_path, dtype="<f4").reshape(-1, 4)
        np.testing.assert_array_equal(frame.points, raw)
        assert 113_110 <= len(frame.points) <= 126_891
        expected_size = (370, 1224) if frame.frame_id == "000000" else (375, 1242)
        assert frame.image.shape == (*expected_size, 3) and frame.image.dtype == np.uint8
        assert frame.calib.image_size == expected_size
        calib_path = folder / "calib" / f"{frame.frame_id}.txt"
        np.testing.assert_allclose(frame.calib.P2.reshape(-1), _file_matrix(calib_path, "P2"))
        np.testing.assert_allclose(
            frame.calib.Tr_velo_to_cam.reshape(-1), _file_matrix(calib_path, "Tr_velo_to_cam")
        )
        objects, dontcare = _file_label_rows(folder / "label_2" / f"{frame.frame_id}.txt")
        ann = frame.annotations
        assert ann.names == [r[0] for r in objects]
        assert len(ann.dontcare_boxes2d) == len(dontcare)
        table = np.array([[float(v) for v in r[1:15]] for r in objects]).reshape(-1, 14)
        np.testing.assert_allclose(ann.boxes2d, table[:, 3:7], atol=1e-4)
        np.testing.assert_allclose(ann.truncation, table[:, 0], atol=1e-6)
        np.testing.assert_array_equal(ann.occlusion, table[:, 1].astype(int))
        # The LiDAR boxes convert back to exactly the file's camera labels.
        location, dims, ry = lidar_to_camera_boxes(np.asarray(ann.boxes3d, np.float64), frame.calib)
        np.testing.assert_allclose(dims, table[:, 7:10], atol=1e-5)
        np.testing.assert_allclose(location, table[:, 10:13], atol=1e-4)
        np.testing.assert_allclose(np.cos(ry - table[:, 13]), 1.0, atol=1e-6)


def test_labels_index_the_classes_and_keep_neighbours(kitti_samples):
    ds = KittiDataset(kitti_samples, "train")
    first = ds[0].annotations
    assert first.names == ["Pedestrian"] and first.labels.tolist() == [1]
    second = ds[1].annotations
    assert dict(zip(second.names, second.labels.tolist())) == {
        "Truck": IGNORE_LABEL,
        "Car": 0,
        "Cyclist": 2,
    }


def test_the_pedestrian_of_frame_0_contains_points(kitti_samples):
    frame = KittiDataset(kitti_samples, "train")[0]
    box = np.asarray(frame.annotations.boxes3d)
    # Camera (x right, z forward) = (1.84, 8.41) → LiDAR (x forward, y left) ≈ (8.41 + 0.33, -1.84).
    assert box[0, 0] == pytest.approx(8.74, abs=0.05) and box[0, 1] == pytest.approx(
        -1.84, abs=0.05
    )
    assert points_in_boxes(frame.points, box).sum() > 100


def test_fov_only_and_lidar_only(kitti_samples):
    full = KittiDataset(kitti_samples, "train")[2]
    fov = KittiDataset(kitti_samples, "train", fov_only=True)[2]
    assert 0 < len(fov.points) < len(full.points) / 2
    assert points_in_image(fov.points, fov.calib, fov.image_size).all()
    lidar = KittiDataset(kitti_samples, "train", lidar_only=True)[0]
    assert lidar.image is None and lidar.image_size == (370, 1224)
    np.testing.assert_array_equal(lidar.points, KittiDataset(kitti_samples, "train")[0].points)
