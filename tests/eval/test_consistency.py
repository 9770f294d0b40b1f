"""Consistency Precision: the reference fixture, a brute-force check, and the options."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from cod_eval import CPEvaluator, KittiObjects, evaluate_cp, evaluate_cp_frames, iou_2d, iou_3d


@pytest.mark.parametrize(
    ("name", "threshold"), [("expected_cp.json", 0.5), ("expected_cp_iou07.json", 0.7)]
)
def test_matches_the_independent_reference(shared_dir: Path, name: str, threshold: float) -> None:
    fixture = shared_dir / "fixtures" / "cp"
    expected = json.loads((fixture / name).read_text())
    assert expected["settings"] == {"iou_3d": threshold, "iou_2d": threshold}
    result = evaluate_cp(
        fixture / "label_2", fixture / "results", iou_3d=threshold, iou_2d=threshold
    )
    for cls, ref in expected["cp"].items():
        got = result[cls]
        assert (got.gt, got.matched_3d, got.tcd) == (ref["gt"], ref["matched_3d"], ref["tcd"])
        assert got.cp == pytest.approx(ref["cp"], abs=1e-9)
    assert result.to_dict()["settings"]["iou_3d"] == threshold


def _brute_force(gts, dts, cls, iou_3d_min, iou_2d_min):
    """Hungarian on every frame's full matrix, straight from the definition."""
    n_gt = matched = tcd = 0
    for gt, dt in zip(gts, dts):
        g = np.flatnonzero(np.char.lower(gt.names.astype(str)) == cls.lower())
        d = np.flatnonzero(np.char.lower(dt.names.astype(str)) == cls.lower())
        n_gt += g.size
        if not g.size or not d.size:
            continue
        m = iou_3d(dt.boxes3d_camera[d], gt.boxes3d_camera[g])
        m[m < iou_3d_min] = 0.0
        rows, cols = linear_sum_assignment(m, maximize=True)
        for r, c in zip(rows, cols):
            if m[r, c] > 0:
                matched += 1
                tcd += (
                    iou_2d(dt.bbox[d[r] : d[r] + 1], gt.bbox[g[c] : g[c] + 1])[0, 0] >= iou_2d_min
                )
    return n_gt, matched, tcd


def _frame(rng, fid, n, *, score=False, base=None):
    if base is None:
        loc = np.column_stack([rng.uniform(-3, 3, n), np.full(n, 1.7), rng.uniform(10, 14, n)])
        dims = np.tile([1.5, 1.7, 4.0], (n, 1))
        ry = rng.uniform(-np.pi, np.pi, n)
        x1, y1 = rng.uniform(0, 200, n), rng.uniform(0, 100, n)
        bbox = np.column_stack([x1, y1, x1 + 60, y1 + 50])
        names = rng.choice(["Car", "Pedestrian"], n)
    else:
        src = rng.integers(0, len(base), n)
        loc = base.location[src] + rng.normal(0, 0.5, (n, 3))
        dims = base.dimensions[src] + rng.normal(0, 0.2, (n, 3))
        ry = base.rotation_y[src] + rng.normal(0, 0.2, n)
        bbox = base.bbox[src] + rng.normal(0, 12, (n, 4))
        names = base.names[src]
    return KittiObjects(
        frame_id=fid,
        names=names,
        truncation=np.zeros(n),
        occlusion=np.zeros(n, dtype=int),
        alpha=np.zeros(n),
        bbox=bbox,
        dimensions=np.abs(dims),
        location=loc,
        rotation_y=ry,
        score=rng.uniform(0, 1, n) if score else None,
    )


@pytest.mark.parametrize("thresholds", [(0.3, 0.5), (0.5, 0.5), (0.1, 0.7)])
def test_equals_brute_force_hungarian_on_crowded_frames(thresholds) -> None:
    rng = np.random.default_rng(11)
    gts, dts = [], []
    for f in range(60):
        gt = _frame(rng, str(f), int(rng.integers(1, 7)))
        gts.append(gt)
        dts.append(_frame(rng, str(f), int(rng.integers(0, 9)), score=True, base=gt))
    result = evaluate_cp_frames(
        gts, dts, classes=["Car", "Pedestrian"], iou_3d=thresholds[0], iou_2d=thresholds[1]
    )
    for cls in ("Car", "Pedestrian"):
        got = result[cls]
        assert (got.gt, got.matched_3d, got.tcd) == _brute_force(gts, dts, cls, *thresholds)


def _box_frame(fid: str, boxes3d, bbox, names=None, score=None):
    boxes3d = np.asarray(boxes3d, dtype=float)
    n = boxes3d.shape[0]
    return KittiObjects(
        frame_id=fid,
        names=names or ["Car"] * n,
        truncation=np.zeros(n),
        occlusion=np.zeros(n, dtype=int),
        alpha=np.zeros(n),
        bbox=np.asarray(bbox, dtype=float),
        dimensions=boxes3d[:, 3:6],
        location=boxes3d[:, 0:3],
        rotation_y=boxes3d[:, 6],
        score=score,
    )


def test_hungarian_beats_greedy_and_zero_iou_pairs_are_no_match() -> None:
    # Equal boxes 4 m long, offset along x by d: IoU = (4 - d) / (4 + d).
    # GT a at x=0, GT b at x=3; line 1 at x=1 (IoU 0.6 with a, 1/3 with b), line 2 at
    # x=-1.2 (IoU 0.54 with a, 0 with b). Giving line 1 its best object (a) would leave
    # line 2 unmatched; the maximal total (1/3 + 0.54 > 0.6) matches both.
    gt = _box_frame(
        "f",
        [[0.0, 1.7, 20, 1.5, 1.7, 4.0, 0], [3.0, 1.7, 20, 1.5, 1.7, 4.0, 0]],
        [[0, 0, 50, 50], [100, 0, 150, 50]],
    )
    lines = _box_frame(
        "f",
        [[1.0, 1.7, 20, 1.5, 1.7, 4.0, 0], [-1.2, 1.7, 20, 1.5, 1.7, 4.0, 0]],
        [[100, 0, 150, 50], [0, 0, 50, 50]],
        score=[0.9, 0.8],
    )
    m = iou_3d(lines.boxes3d_camera, gt.boxes3d_camera)
    np.testing.assert_allclose(m, [[0.6, 1 / 3], [2.8 / 5.2, 0.0]], atol=1e-12)
    result = evaluate_cp_frames([gt], [lines], classes=["Car"], iou_3d=0.25)
    assert result["Car"].matched_3d == 2  # line 1 -> b, line 2 -> a
    assert result["Car"].tcd == 2  # and their bboxes belong to those objects
    strict = evaluate_cp_frames([gt], [lines], classes=["Car"], iou_3d=0.7)
    assert strict["Car"].matched_3d == 0 and strict["Car"].cp == 0.0


def test_swapped_bboxes_are_matched_in_3d_but_not_consistent() -> None:
    boxes = [[0.0, 1.7, 20, 1.5, 1.7, 4.0, 0], [6.0, 1.7, 20, 1.5, 1.7, 4.0, 0]]
    gt = _box_frame("f", boxes, [[0, 0, 50, 50], [100, 0, 150, 50]])
    swapped = _box_frame("f", boxes, [[100, 0, 150, 50], [0, 0, 50, 50]], score=[0.9, 0.4])
    r = evaluate_cp_frames([gt], [swapped], classes=["Car"])["Car"]
    assert (r.gt, r.results, r.matched_3d, r.tcd) == (2, 2, 2, 0)
    assert r.cp == 0.0 and r.consistency_rate == 0.0


def test_score_threshold_and_precision_form_rate() -> None:
    boxes = [[0.0, 1.7, 20, 1.5, 1.7, 4.0, 0], [6.0, 1.7, 20, 1.5, 1.7, 4.0, 0]]
    gt = _box_frame("f", boxes, [[0, 0, 50, 50], [100, 0, 150, 50]])
    far = [[30.0, 1.7, 40, 1.5, 1.7, 4.0, 0]]
    lines = _box_frame(
        "f",
        boxes + far,
        [[0, 0, 50, 50], [100, 0, 150, 50], [300, 0, 350, 50]],
        score=[0.9, 0.3, 0.8],
    )
    every = evaluate_cp_frames([gt], [lines], classes=["Car"])["Car"]
    assert (every.results, every.tcd, every.cp, every.consistency_rate) == (
        3,
        2,
        100.0,
        pytest.approx(200 / 3),
    )
    high = evaluate_cp_frames([gt], [lines], classes=["Car"], score_threshold=0.5)
    assert (high["Car"].results, high["Car"].tcd, high["Car"].cp) == (2, 1, 50.0)
    assert high.to_dict()["settings"]["score_threshold"] == 0.5


def test_difficulty_filter_drops_hard_ground_truth() -> None:
    boxes = [[0.0, 1.7, 20, 1.5, 1.7, 4.0, 0], [6.0, 1.7, 20, 1.5, 1.7, 4.0, 0]]
    gt = _box_frame("f", boxes, [[0, 0, 50, 50], [100, 0, 150, 20]])  # second is 20 px high
    lines = _box_frame("f", boxes, [[0, 0, 50, 50], [100, 0, 150, 20]], score=[0.9, 0.9])
    all_gt = evaluate_cp_frames([gt], [lines], classes=["Car"])["Car"]
    easy = evaluate_cp_frames([gt], [lines], classes=["Car"], difficulty="easy")["Car"]
    assert (all_gt.gt, all_gt.tcd) == (2, 2)
    assert (easy.gt, easy.tcd) == (1, 1)
    with pytest.raises(ValueError, match="unknown difficulty"):
        evaluate_cp_frames([gt], [lines], difficulty="medium")


def test_evaluator_collects_frames_like_the_function(shared_dir: Path) -> None:
    from cod_eval.kitti_dirs import load_kitti_dirs

    fixture = shared_dir / "fixtures" / "cp"
    loaded = load_kitti_dirs(fixture / "label_2", fixture / "results")
    evaluator = CPEvaluator(iou_3d=0.7, iou_2d=0.7)
    for g, d in zip(loaded.gt, loaded.dt):
        evaluator.process(g, d)
    assert len(evaluator) == len(loaded.gt)
    ref = evaluate_cp_frames(loaded.gt, loaded.dt, iou_3d=0.7, iou_2d=0.7)
    assert evaluator.evaluate().to_dict() == ref.to_dict()
    with pytest.raises(ValueError, match="given with result"):
        evaluator.process(loaded.gt[0], dataclasses.replace(loaded.dt[0], frame_id="zzz"))


def test_bad_thresholds_are_errors() -> None:
    gt = _box_frame("f", [[0.0, 1.7, 20, 1.5, 1.7, 4.0, 0]], [[0, 0, 50, 50]])
    with pytest.raises(ValueError, match="iou_3d must lie in"):
        evaluate_cp_frames([gt], [gt], iou_3d=1.5)


def test_a_class_without_ground_truth_gets_a_note_as_its_kitti_ap_does() -> None:
    boxes = [[0.0, 1.7, 20, 1.5, 1.7, 4.0, 0]]
    gt = _box_frame("f", boxes, [[0, 0, 50, 50]])
    lines = _box_frame("f", boxes, [[0, 0, 50, 50]], score=[0.9])
    result = evaluate_cp_frames([gt], [lines], classes=["Car", "Cyclist"])
    assert result["Cyclist"].gt == 0 and result["Cyclist"].cp == 0.0
    assert result.messages == ["Cyclist: no ground-truth objects, so its CP is 0 (undefined)"]
    small = _box_frame("f", boxes, [[0, 0, 50, 20]])  # 20 px high: no moderate object
    moderate = evaluate_cp_frames([small], [lines], classes=["Car"], difficulty="moderate")
    assert moderate.messages == [
        "Car: no ground-truth objects at moderate difficulty, so its CP is 0 (undefined)"
    ]
    assert evaluate_cp_frames([gt], [lines], classes=["Car"]).messages == []
