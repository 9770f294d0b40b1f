"""Bad input gives a one-line error naming the file; an empty point cloud is a valid frame."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from cod_core.errors import CodInputError
from cod_datasets.kitti import KittiDataset


@pytest.fixture
def kitti_copy(synthetic_kitti, tmp_path):
    root = tmp_path / "k"
    shutil.copytree(synthetic_kitti, root)
    return root


def _load(root, frame_id="000000"):
    return KittiDataset(root, "train").load(frame_id)


def _one_line(exc: pytest.ExceptionInfo, path) -> None:
    text = str(exc.value)
    assert "\n" not in text and str(path) in text


def test_bin_size_not_multiple_of_16(kitti_copy):
    path = kitti_copy / "training/velodyne/000000.bin"
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(CodInputError, match="not a multiple of 16") as exc:
        _load(kitti_copy)
    _one_line(exc, path)


def test_nan_coordinates(kitti_copy):
    path = kitti_copy / "training/velodyne/000000.bin"
    points = np.fromfile(path, "<f4").reshape(-1, 4)
    points[5, 2] = np.nan
    points.tofile(path)
    with pytest.raises(CodInputError, match="NaN or infinite coordinates") as exc:
        _load(kitti_copy)
    _one_line(exc, path)


@pytest.mark.parametrize(
    "folder,suffix,message",
    [
        ("calib", "txt", "calibration file not found"),
        ("image_2", "png", "image file not found"),
        ("label_2", "txt", "label file not found"),
    ],
)
def test_missing_files(kitti_copy, folder, suffix, message):
    path = kitti_copy / "training" / folder / f"000000.{suffix}"
    path.unlink()
    with pytest.raises(CodInputError, match=message) as exc:
        _load(kitti_copy)
    _one_line(exc, path)


def test_malformed_label_line(kitti_copy):
    path = kitti_copy / "training/label_2/000000.txt"
    lines = path.read_text().splitlines()
    lines.insert(1, "Car 0.00 0 1.0 10 20 30")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CodInputError, match="line 2 has 7 columns") as exc:
        _load(kitti_copy)
    _one_line(exc, path)
    lines[1] = "Car 0.00 0 x 10 20 30 40 1.5 1.6 3.9 1 2 20 0.1"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CodInputError, match="line 2 has a non-numeric value"):
        _load(kitti_copy)


def test_empty_point_cloud_is_a_valid_frame(kitti_copy):
    (kitti_copy / "training/velodyne/000000.bin").write_bytes(b"")
    frame = _load(kitti_copy)
    assert frame.points.shape == (0, 4) and frame.points.dtype == np.float32
    assert len(frame.annotations) >= 1
    fov = KittiDataset(kitti_copy, "train", fov_only=True)[0]
    assert fov.points.shape == (0, 4)


def test_unknown_split_lists_the_known_ones(kitti_copy):
    with pytest.raises(CodInputError, match=r"no split 'tset' \(ImageSets has: train, val\)"):
        KittiDataset(kitti_copy, "tset")
