"""The class confusion: each ground-truth object counted under its own class when a detection of
its class overlaps it, else under the class of the best other detection, else missed."""

from __future__ import annotations

import numpy as np
import pytest

from cod_eval import KittiObjects, class_confusion, iou_3d

SIZE = {"Car": (1.5, 1.6, 3.9), "Pedestrian": (1.7, 0.6, 0.8), "Cyclist": (1.7, 0.6, 1.8),
        "Van": (2.0, 1.9, 4.5)}  # fmt: skip  # h, w, l


def frame(frame_id, objects, *, scores=None):
    """``objects``: ``(class, x, z[, size class])`` bottom centres in the camera frame, yaw 0
    (length along x), the size of ``size class`` (default the class's own)."""
    n = len(objects)
    return KittiObjects(
        frame_id=frame_id,
        names=np.array([o[0] for o in objects], dtype=str),
        truncation=None if scores is not None else np.zeros(n),
        occlusion=None if scores is not None else np.zeros(n, dtype=np.int64),
        alpha=np.zeros(n),
        bbox=np.tile([100.0, 100.0, 200.0, 200.0], (n, 1)),
        dimensions=np.array([SIZE[o[-1] if len(o) > 3 else o[0]] for o in objects]).reshape(n, 3),
        location=np.array([[o[1], 1.6, o[2]] for o in objects]).reshape(n, 3),
        rotation_y=np.zeros(n),
        score=None if scores is None else np.asarray(scores, dtype=float),
    )


def boxes(f):
    """Camera boxes ``x, y, z, h, w, l, ry`` of a frame (the 3D IoU's input)."""
    return np.concatenate([f.location, f.dimensions, f.rotation_y[:, None]], axis=1)


def counts(gt, dt, **kwargs):
    return class_confusion(gt, dt, **kwargs)["counts"]


def test_an_object_found_under_another_class_is_counted_there():
    gt = [frame("0", [("Cyclist", 0.0, 10.0), ("Pedestrian", 5.0, 20.0), ("Car", -6.0, 30.0)])]
    # a Pedestrian box on the cyclist, a Car box on the car, nothing near the pedestrian
    dt = [frame("0", [("Pedestrian", 0.0, 10.0), ("Car", -6.0, 30.0)], scores=[0.9, 0.8])]
    result = counts(gt, dt)
    assert result["Cyclist"] == {"Car": 0, "Pedestrian": 1, "Cyclist": 0, "other": 0,
                                 "missed": 0, "objects": 1}  # fmt: skip
    assert result["Pedestrian"]["missed"] == 1 and result["Pedestrian"]["objects"] == 1
    assert result["Car"]["Car"] == 1


def test_an_own_class_detection_over_the_threshold_wins_over_a_better_other_one():
    gt = [frame("0", [("Cyclist", 0.0, 10.0)])]
    # a Cyclist box shifted 0.9 m along its length, a Pedestrian box on the cyclist
    dt = [frame("0", [("Cyclist", 0.9, 10.0), ("Pedestrian", 0.0, 10.0)], scores=[0.2, 0.9])]
    ious = iou_3d(boxes(dt[0]), boxes(gt[0]))[:, 0]
    assert 0.25 < ious[0] < ious[1]
    assert counts(gt, dt)["Cyclist"]["Cyclist"] == 1  # as the loose Cyclist AP counts it
    # under the threshold the own-class box does not count: the Pedestrian box decides
    assert counts(gt, dt, iou_3d=float(ious[0]) + 0.01)["Cyclist"]["Pedestrian"] == 1
    # of two other-class boxes, the larger IoU decides (not the score): a cyclist-sized Car box
    dt = [frame("0", [("Pedestrian", 0.0, 10.0), ("Car", 0.6, 10.0, "Cyclist")],
                scores=[0.9, 0.1])]  # fmt: skip
    ious = iou_3d(boxes(dt[0]), boxes(gt[0]))[:, 0]
    assert 0.25 < ious[0] < ious[1]
    assert counts(gt, dt)["Cyclist"]["Car"] == 1


def test_the_iou_threshold_and_classes_outside_the_benchmark():
    gt = [frame("0", [("Car", 0.0, 10.0)]), frame("1", [("Car", 0.0, 10.0)])]
    dt = [frame("0", [("Van", 0.0, 10.0)], scores=[0.5]),
          frame("1", [("Car", 2.5, 10.0)], scores=[0.5])]  # fmt: skip
    iou = float(iou_3d(boxes(dt[1]), boxes(gt[1]))[0, 0])
    assert 0.0 < iou < 0.5
    loose = counts(gt, dt, iou_3d=iou)  # the threshold itself counts
    assert loose["Car"]["other"] == 1 and loose["Car"]["Car"] == 1
    strict = counts(gt, dt, iou_3d=min(1.0, iou + 0.01))
    assert strict["Car"]["Car"] == 0 and strict["Car"]["missed"] == 1
    # a Van ground-truth object is not counted; a frame without detections misses everything
    empty = counts([frame("0", [("Van", 0.0, 5.0), ("Cyclist", 3.0, 8.0)])],
                   [frame("0", [], scores=[])])  # fmt: skip
    assert set(empty) == {"Car", "Pedestrian", "Cyclist"}
    assert empty["Cyclist"]["missed"] == 1 and empty["Car"]["objects"] == 0


def test_every_object_is_counted_once():
    rng = np.random.default_rng(0)
    names = ("Car", "Pedestrian", "Cyclist", "Van")
    gt, dt = [], []
    for i in range(6):
        objects = [(names[rng.integers(4)], rng.uniform(-8, 8), rng.uniform(5, 40))
                   for _ in range(rng.integers(0, 8))]  # fmt: skip
        found = [(names[rng.integers(4)], x + rng.normal(0, 0.4), z + rng.normal(0, 0.4))
                 for _, x, z in objects if rng.random() < 0.8]  # fmt: skip
        gt.append(frame(str(i), objects))
        dt.append(frame(str(i), found, scores=rng.random(len(found))))
    result = counts(gt, dt)
    for name, row in result.items():
        expected = sum(int(np.sum(f.names == name)) for f in gt)
        assert row["objects"] == expected
        assert sum(v for k, v in row.items() if k != "objects") == expected, (name, row)


def test_objects_in_other_frames_never_match_and_bad_input_is_refused():
    gt = [frame("0", [("Cyclist", 0.0, 10.0)]), frame("1", [])]
    dt = [frame("0", [], scores=[]), frame("1", [("Cyclist", 0.0, 10.0)], scores=[0.9])]
    assert counts(gt, dt)["Cyclist"]["missed"] == 1
    with pytest.raises(ValueError, match="2 ground-truth frames but 1 result"):
        class_confusion(gt, dt[:1])
    with pytest.raises(ValueError, match="frame order differs"):
        class_confusion(gt, dt[::-1])
    with pytest.raises(ValueError, match="iou_3d must lie in"):
        class_confusion(gt, dt, iou_3d=0.0)
