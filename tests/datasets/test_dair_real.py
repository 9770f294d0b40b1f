"""The DAIR-V2X-I adapter on the real infrastructure frame (shared/data/dair_v2x_i_samples)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cod_core.errors import CodInputError
from cod_core.geometry import points_in_boxes
from cod_datasets.dair import CLASS_MERGE, DAIR_CLASSES, DairV2XIDataset


def _json_objects(dair_samples):
    return json.loads((dair_samples / "label" / "virtuallidar" / "001366.json").read_text())


def test_lidar_only_frame_reads_points_and_boxes(dair_samples):
    frame = DairV2XIDataset(dair_samples, "train", lidar_only=True)[0]
    assert frame.frame_id == "001366"
    assert frame.points.shape == (53_653, 4)
    assert np.isfinite(frame.points).all()
    assert frame.meta["pcd"]["encoding"] == "binary_compressed"
    # The sample ships no calibration: the frame has none (not a placeholder) and no image size.
    assert frame.calib is None and frame.calib_used is None and frame.image_size is None
    objects = _json_objects(dair_samples)
    ann = frame.annotations
    assert len(ann) == len(objects) == 8
    assert frame.meta["source_types"] == [o["type"] for o in objects]
    assert ann.names == [CLASS_MERGE.get(o["type"], o["type"]) for o in objects]
    assert ann.labels.tolist() == [
        2,
        2,
        2,
        0,
        0,
        0,
        -1,
        0,
    ]  # Motorcyclist → Cyclist; Trafficcone kept, ignored
    # Boxes as the file states them: centre, l along the heading, w, h, yaw — no swap, no negation.
    expected = np.array(
        [
            [float(o["3d_location"][k]) for k in "xyz"]
            + [float(o["3d_dimensions"][k]) for k in "lwh"]
            + [float(o["rotation"])]
            for o in objects
        ]
    )
    np.testing.assert_allclose(ann.boxes3d, expected, rtol=1e-6, atol=1e-5)
    inside = points_in_boxes(frame.points, np.asarray(ann.boxes3d)).sum(axis=1)
    assert (inside > 0).all(), inside
    assert inside[np.array(ann.names) == "Car"].min() >= 20
    # Without a calibration the 2D boxes and alpha are the annotators' values from the file.
    box2d = [[float(o["2d_box"][k]) for k in ("xmin", "ymin", "xmax", "ymax")] for o in objects]
    np.testing.assert_allclose(ann.boxes2d, box2d, rtol=1e-6)
    assert frame.meta["boxes2d_known"] == [True] * 8
    np.testing.assert_allclose(ann.alpha, [float(o["alpha"]) for o in objects])


def test_lidar_only_frame_without_calibration_or_2d_box(dair_samples, tmp_path):
    """An object lacking ``2d_box`` in a frame without calibration: 2D box unknown, flagged."""
    objects = _json_objects(dair_samples)
    del objects[3]["2d_box"]
    (tmp_path / "label" / "virtuallidar").mkdir(parents=True)
    (tmp_path / "label" / "virtuallidar" / "001366.json").write_text(json.dumps(objects))
    (tmp_path / "velodyne").mkdir()
    (tmp_path / "velodyne" / "001366.pcd").symlink_to(dair_samples / "velodyne" / "001366.pcd")
    dataset = DairV2XIDataset(tmp_path, "train", lidar_only=True)
    frame = dataset[0]
    assert frame.calib is None
    known = frame.meta["boxes2d_known"]
    assert known == [i != 3 for i in range(8)]
    assert np.asarray(frame.annotations.boxes2d)[3].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert dataset.load_annotations("001366").boxes2d.shape == (8, 4)


def test_frame_without_calibration_is_augmented_and_not_perturbed(dair_samples):
    from cod_core.geometry import CalibrationNoise
    from cod_datasets.augmentation import AugmentationConfig

    plain = DairV2XIDataset(dair_samples, "train", lidar_only=True)[0]
    dataset = DairV2XIDataset(
        dair_samples,
        "train",
        lidar_only=True,
        augment=AugmentationConfig(seed=1),
        calibration_noise=CalibrationNoise.isotropic(rotation_deg=1.0, translation_m=0.1),
    )
    frame = dataset[0]
    assert frame.calib is None and frame.calib_used is None
    assert "calibration_noise" not in frame.meta
    aug = frame.meta["augmentation"]
    assert aug["flip"] is False  # no image size: no flip
    # Rotation and scaling moved points and boxes together: the same points stay inside.
    before = points_in_boxes(plain.points, np.asarray(plain.annotations.boxes3d)).sum(axis=1)
    after = points_in_boxes(frame.points, np.asarray(frame.annotations.boxes3d)).sum(axis=1)
    assert aug["rotation"] != 0.0 and np.abs(before - after).max() <= 2, (before, after)


def test_all_ten_classes_without_merge(dair_samples):
    frame = DairV2XIDataset(dair_samples, "train", lidar_only=True, class_merge=False)[0]
    types = [o["type"] for o in _json_objects(dair_samples)]
    assert frame.annotations.names == types
    assert frame.annotations.labels.tolist() == [DAIR_CLASSES.index(t) for t in types]


def test_missing_image_is_a_clear_error(dair_samples):
    with pytest.raises(CodInputError, match=r"image/001366\.jpg: image file not found"):
        DairV2XIDataset(dair_samples, "train")[0]


def test_an_inverted_2d_box_is_an_error_naming_the_label_file(dair_samples, tmp_path):
    """As cod-eval's readers refuse one in a KITTI file; before, it was read and failed later,
    in prediction or evaluation, naming no file."""
    objects = _json_objects(dair_samples)
    box = objects[2]["2d_box"]
    box["xmin"], box["xmax"] = box["xmax"], box["xmin"]
    label = tmp_path / "label" / "virtuallidar" / "001366.json"
    label.parent.mkdir(parents=True)
    label.write_text(json.dumps(objects))
    (tmp_path / "velodyne").mkdir()
    (tmp_path / "velodyne" / "001366.pcd").symlink_to(dair_samples / "velodyne" / "001366.pcd")
    dataset = DairV2XIDataset(tmp_path, "train", lidar_only=True)
    with pytest.raises(CodInputError, match=r"001366\.json: object 2: inverted 2d_box"):
        dataset[0]
