"""The class confusion: each ground-truth object counted under the class of its best 3D detection."""

from __future__ import annotations

import numpy as np
import pytest
from hand_scores import run_scores

from cod_core.benchmark.class_confusion import class_confusion
from cod_core.benchmark.plan import RunPlan, RunSettings, make_plan
from cod_core.benchmark.tables import confusion_table
from cod_eval.iou import iou_3d
from cod_eval.kitti_objects import KittiObjects

SIZE = {"Car": (1.5, 1.6, 3.9), "Pedestrian": (1.7, 0.6, 0.8), "Cyclist": (1.7, 0.6, 1.8),
        "Van": (2.0, 1.9, 4.5)}  # fmt: skip  # h, w, l


def frame(frame_id, objects, *, scores=None):
    """``objects``: ``(class, x, z)`` bottom centres in the camera frame, yaw 0 (length along x)."""
    n = len(objects)
    return KittiObjects(
        frame_id=frame_id,
        names=np.array([o[0] for o in objects], dtype=str),
        truncation=None if scores is not None else np.zeros(n),
        occlusion=None if scores is not None else np.zeros(n, dtype=np.int64),
        alpha=np.zeros(n),
        bbox=np.tile([100.0, 100.0, 200.0, 200.0], (n, 1)),
        dimensions=np.array([SIZE[o[0]] for o in objects]).reshape(n, 3),
        location=np.array([[o[1], 1.6, o[2]] for o in objects]).reshape(n, 3),
        rotation_y=np.zeros(n),
        score=None if scores is None else np.asarray(scores, dtype=float),
    )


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


def test_the_largest_iou_decides_not_the_score_nor_the_own_class():
    gt = [frame("0", [("Cyclist", 0.0, 10.0)])]
    # a Cyclist box shifted 0.9 m along its length (lower IoU, higher score), a Pedestrian on it
    dt = [frame("0", [("Cyclist", 0.9, 10.0), ("Pedestrian", 0.0, 10.0)], scores=[0.9, 0.2])]
    ious = iou_3d(_boxes(dt[0]), _boxes(gt[0]))[:, 0]
    assert 0.25 < ious[0] < ious[1]
    assert counts(gt, dt)["Cyclist"]["Pedestrian"] == 1


def _boxes(f):
    """Camera boxes ``x, y, z, h, w, l, ry`` of a frame (cod-eval's 3D IoU input)."""
    return np.concatenate([f.location, f.dimensions, f.rotation_y[:, None]], axis=1)


def test_the_iou_threshold_and_classes_outside_the_benchmark():
    gt = [frame("0", [("Car", 0.0, 10.0)]), frame("1", [("Car", 0.0, 10.0)])]
    dt = [frame("0", [("Van", 0.0, 10.0)], scores=[0.5]),
          frame("1", [("Car", 2.5, 10.0)], scores=[0.5])]  # fmt: skip
    iou = iou_3d(_boxes(dt[1]), _boxes(gt[1]))[0, 0]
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


def test_objects_in_other_frames_never_match():
    gt = [frame("0", [("Cyclist", 0.0, 10.0)]), frame("1", [])]
    dt = [frame("0", [], scores=[]), frame("1", [("Cyclist", 0.0, 10.0)], scores=[0.9])]
    assert counts(gt, dt)["Cyclist"]["missed"] == 1
    with pytest.raises(ValueError, match="2 ground-truth frames but 1 result"):
        class_confusion(gt, dt[:1])
    with pytest.raises(ValueError, match="iou_3d must lie in"):
        class_confusion(gt, dt, iou_3d=0.0)


def _plan(**settings) -> RunPlan:
    return make_plan(RunSettings(detector="pillarnet", **settings))


def test_the_report_table_and_older_scores_without_it():
    row = {"Car": 0, "Pedestrian": 15, "Cyclist": 3, "other": 0, "missed": 1, "objects": 19}
    confusion = {"iou_3d": 0.25, "counts": {c: dict(row) for c in ("Car", "Pedestrian",
                                                                    "Cyclist")}}  # fmt: skip
    scores = run_scores()
    for name in scores:
        scores[name]["class_confusion"] = confusion
    plan = _plan()
    table = confusion_table(plan, scores)
    assert [r[:2] for r in table.rows][:3] == [("pillarnet alone", c) for c in
                                              ("Car", "Ped.", "Cyc.")]  # fmt: skip
    assert table.rows[2][2:] == ("0", "15", "3", "0", "1", "19")
    assert [r[0] for r in table.rows][3:] == ["COD"] * 3
    # a mean over seeds keeps one decimal
    scores["cod-none"]["class_confusion"] = {
        "iou_3d": 0.25, "counts": {c: dict(row, Pedestrian=14.5) for c in confusion["counts"]}
    }  # fmt: skip
    assert confusion_table(plan, scores).rows[4][3] == "14.5"
    # scores evaluated before the confusion existed: no table (run_tables leaves it out; the
    # micro run's test checks the table in a report)
    assert confusion_table(plan, run_scores()) is None
    ablation = confusion_table(
        _plan(ablation=True), {**scores, "cod_clean-none": scores["cod-none"]}
    )
    assert [r[0] for r in ablation.rows][3:6] == ["COD, trained without noise"] * 3
