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
    assert frame.meta["calibration_missing"] is True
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


def test_all_ten_classes_without_merge(dair_samples):
    frame = DairV2XIDataset(dair_samples, "train", lidar_only=True, class_merge=False)[0]
    types = [o["type"] for o in _json_objects(dair_samples)]
    assert frame.annotations.names == types
    assert frame.annotations.labels.tolist() == [DAIR_CLASSES.index(t) for t in types]


def test_missing_image_is_a_clear_error(dair_samples):
    with pytest.raises(CodInputError, match=r"image/001366\.jpg: image file not found"):
        DairV2XIDataset(dair_samples, "train")[0]
