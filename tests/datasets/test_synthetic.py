"""The synthetic generator, read back through the real adapters."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cod_core.geometry import boxes3d_to_boxes2d, points_in_boxes
from cod_datasets.dair import DairV2XIDataset
from cod_datasets.kitti import KittiDataset
from cod_datasets.synthetic import write_synthetic_dataset


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x1, y1 = np.maximum(a[:, 0], b[:, 0]), np.maximum(a[:, 1], b[:, 1])
    x2, y2 = np.minimum(a[:, 2], b[:, 2]), np.minimum(a[:, 3], b[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def _frames(root):
    return [*KittiDataset(root, "train"), *KittiDataset(root, "val")]


def test_files_look_like_kitti(synthetic_kitti):
    frames = _frames(synthetic_kitti)
    assert [f.frame_id for f in frames] == ["000000", "000001", "000002", "000003"]
    for frame in frames:
        assert frame.image.shape == (375, 1242, 3)
        assert 90_000 < len(frame.points) < 131_072
        assert frame.points[:, 3].min() >= 0 and frame.points[:, 3].max() <= 1
        assert len(frame.annotations) >= 1
        assert set(frame.annotations.names) <= {"Car", "Van", "Pedestrian", "Cyclist"}
    meta = json.loads((synthetic_kitti / "synthetic_meta.json").read_text())
    assert meta["seed"] == 7 and meta["split"] == {"train": 3, "val": 1}


def _clear_ious(root):
    """IoU of projected 3D box and label 2D box per unoccluded, untruncated object, with names."""
    ious, names = [], []
    for frame in _frames(root):
        ann = frame.annotations
        clear = (np.asarray(ann.occlusion) == 0) & (np.asarray(ann.truncation) == 0)
        projected, valid = boxes3d_to_boxes2d(
            np.asarray(ann.boxes3d, np.float64)[clear], frame.calib
        )
        assert valid.all()
        ious.extend(_iou(projected, np.asarray(ann.boxes2d, np.float64)[clear]))
        names.extend(n for n, c in zip(ann.names, clear) if c)
    return np.array(ious), np.array(names)


def test_projected_boxes_lie_on_the_rendered_pixels(synthetic_kitti):
    """The issue's bar: IoU(projected 3D box, label 2D box) ≥ 0.9 on average, ≥ 0.75 each."""
    ious, names = _clear_ious(synthetic_kitti)
    people = np.isin(names, ["Pedestrian", "Cyclist"])
    assert people.sum() >= 3 and (~people).sum() >= 5, names
    assert ious.mean() >= 0.9, (names, ious)
    assert ious.min() >= 0.75, (names, ious)


def test_visible_objects_within_40m_have_points(synthetic_kitti):
    checked = 0
    for frame in _frames(synthetic_kitti):
        ann = frame.annotations
        boxes = np.asarray(ann.boxes3d, np.float64)
        near = (np.hypot(boxes[:, 0], boxes[:, 1]) < 40) & (np.asarray(ann.occlusion) == 0)
        counts = points_in_boxes(frame.points, boxes[near]).sum(axis=1)
        assert (counts >= 10).all(), (frame.frame_id, counts)
        checked += int(near.sum())
    assert checked >= 5


def test_same_seed_gives_identical_files(synthetic_kitti, tmp_path):
    again = write_synthetic_dataset(
        out_dir=tmp_path / "again", frames=4, seed=7, split={"train": 3, "val": 1}
    )
    first = sorted(
        p.relative_to(synthetic_kitti) for p in synthetic_kitti.rglob("*") if p.is_file()
    )
    second = sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert first == second and len(first) == 4 * 4 + 3
    for rel in first:
        assert (synthetic_kitti / rel).read_bytes() == (again / rel).read_bytes(), rel
    other = write_synthetic_dataset(
        out_dir=tmp_path / "other", frames=1, seed=8, split={"train": 1}
    )
    assert (other / "training/velodyne/000000.bin").read_bytes() != (
        again / "training/velodyne/000000.bin"
    ).read_bytes()


def test_dair_variant(synthetic_dair):
    frame = DairV2XIDataset(synthetic_dair, "train")[0]
    true = DairV2XIDataset(synthetic_dair, "train", use_true_calibration=True)[0]
    assert frame.image.shape == (1080, 1920, 3)
    assert frame.meta["pcd"]["encoding"] == "binary_compressed"
    assert len(frame.annotations) >= 3
    meta = json.loads((synthetic_dair / "synthetic_meta.json").read_text())
    error = meta["calibration_error"]
    assert error["rotation_deg"] == 0.5 and error["translation_m"] == 0.05
    # The written extrinsic differs from the rendering one by exactly the recorded error.
    R_err, t_err = np.array(error["rotation_matrix"]), np.array(error["translation"])
    tr_true, tr_written = true.calib.Tr_velo_to_cam, frame.calib.Tr_velo_to_cam
    np.testing.assert_allclose(tr_written[:, :3], R_err @ tr_true[:, :3], atol=1e-9)
    np.testing.assert_allclose(tr_written[:, 3], R_err @ tr_true[:, 3] + t_err, atol=1e-9)
    angle = np.degrees(np.arccos((np.trace(R_err) - 1) / 2))
    assert angle == pytest.approx(0.5, abs=1e-6)
    # With the true extrinsic the projected boxes match the rendered ones better.
    ann = true.annotations
    clear = (np.asarray(ann.occlusion) == 0) & (np.asarray(ann.truncation) == 0)
    boxes = np.asarray(ann.boxes3d, np.float64)[clear]
    with_true = _iou(
        boxes3d_to_boxes2d(boxes, true.calib)[0], np.asarray(ann.boxes2d, np.float64)[clear]
    )
    with_written = _iou(
        boxes3d_to_boxes2d(boxes, frame.calib)[0], np.asarray(ann.boxes2d, np.float64)[clear]
    )
    assert with_true.mean() >= 0.8 and with_written.mean() < with_true.mean()
    assert points_in_boxes(frame.points, boxes).sum(axis=1).min() >= 1


def _files(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "options",
    [
        {"format": "kitti", "frames": 4, "seed": 7, "split": {"train": 2, "val": 1, "test": 1}},
        {"format": "dair-v2x-i", "frames": 3, "seed": 3, "split": {"train": 2, "val": 1},
         "image_scale": 0.25},
    ],
    ids=["kitti", "dair-v2x-i"],
)  # fmt: skip
def test_two_workers_write_the_same_files_as_one(tmp_path, options):
    """The worker count is a speed setting: every file (labels, data_info order, meta) is the same."""
    done: list[tuple[int, int]] = []
    one = write_synthetic_dataset(out_dir=tmp_path / "one", workers=1, **options)
    two = write_synthetic_dataset(
        out_dir=tmp_path / "two", workers=2, on_frame=lambda d, t: done.append((d, t)), **options
    )
    first, second = _files(one), _files(two)
    assert first.keys() == second.keys() and len(first) > 3 * options["frames"]
    for rel, data in first.items():
        assert second[rel] == data, rel
    frames = options["frames"]
    assert done == [(i, frames) for i in range(1, frames + 1)]
