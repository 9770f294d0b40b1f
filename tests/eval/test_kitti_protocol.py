"""The KITTI protocol: the official devkit's numbers, and a literal transcription of
``evaluate_object.cpp`` (per frame, per object, per threshold loops) on random crowded
scenes, so that the vectorized assignment is checked where objects compete for detections.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cod_eval import KittiObjects, evaluate_kitti, evaluate_kitti_frames, iou_2d, iou_3d, iou_bev
from cod_eval.kitti_classes import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT, min_overlap
from cod_eval.kitti_protocol import kitti_thresholds

DEVKIT_KEYS = {
    "bbox": "detection",
    "bev": "detection_ground",
    "3d": "detection_3d",
    "aos": "orientation",
}


# --------------------------------------------------------------------------- devkit numbers


def test_reproduces_all_72_official_devkit_numbers(shared_dir: Path) -> None:
    fixture = shared_dir / "fixtures" / "kitti_eval"
    expected = json.loads((fixture / "expected_official_devkit.json").read_text())
    result = evaluate_kitti(fixture / "label_2", fixture / "results")
    compared = 0
    for cls in ("Car", "Pedestrian", "Cyclist"):
        for metric, key in DEVKIT_KEYS.items():
            ref = expected[f"{cls.lower()}_{key}"]
            ap = result.ap[cls][metric]
            for variant, got in (("R11", ap.r11), ("R40", ap.r40)):
                assert got == pytest.approx(ref[variant], abs=0.01), (cls, metric, variant)
                compared += len(got)
    assert compared == 72


# --------------------------------------------------------------------- literal transcription


def _ref_clean(gt: KittiObjects, dt: KittiObjects, cls: str, d: int):
    cls = cls.lower()
    ig_gt, n_gt = [], 0
    for i in range(len(gt)):
        name = gt.names[i].lower()
        height = gt.bbox[i, 3] - gt.bbox[i, 1]
        if name == cls:
            valid = 1
        elif cls == "pedestrian" and name == "person_sitting":  # noqa: SIM114 (as the C++)
            valid = 0
        elif cls == "car" and name == "van":
            valid = 0
        else:
            valid = -1
        ignore = (
            gt.occlusion[i] > MAX_OCCLUSION[d]
            or gt.truncation[i] > MAX_TRUNCATION[d]
            or height <= MIN_HEIGHT[d]
        )
        if valid == 1 and not ignore:
            ig_gt.append(0)
            n_gt += 1
        elif valid == 0 or (ignore and valid == 1):
            ig_gt.append(1)
        else:
            ig_gt.append(-1)
    dc = [i for i in range(len(gt)) if gt.names[i].lower() == "dontcare"]
    ig_det = []
    for j in range(len(dt)):
        valid = 1 if dt.names[j].lower() == cls else -1
        height = int(abs(dt.bbox[j, 1] - dt.bbox[j, 3]))
        if height < MIN_HEIGHT[d]:
            ig_det.append(1)
        elif valid == 1:
            ig_det.append(0)
        else:
            ig_det.append(-1)
    return ig_gt, ig_det, dc, n_gt


def _ref_stats(ov, ov_dc, gt, dt, ig_gt, ig_det, min_ov, compute_fp, compute_aos=False, thresh=0.0):
    no_det = -10000000  # evaluate_object.cpp: NO_DETECTION
    n_det = len(dt)
    assigned = [False] * n_det
    below = [compute_fp and dt.score[j] < thresh for j in range(n_det)]
    tp = fp = fn = 0
    v, delta = [], []
    for i in range(len(gt)):
        if ig_gt[i] == -1:
            continue
        det_idx, valid, max_ov, assigned_ignored = -1, no_det, 0.0, False
        for j in range(n_det):
            if ig_det[j] == -1 or assigned[j] or below[j]:
                continue
            o = ov[j, i]
            if not compute_fp and o > min_ov and dt.score[j] > valid:
                det_idx, valid = j, dt.score[j]
            elif compute_fp and o > min_ov and (o > max_ov or assigned_ignored) and ig_det[j] == 0:
                max_ov, det_idx, valid, assigned_ignored = o, j, 1, False
            elif compute_fp and o > min_ov and valid == no_det and ig_det[j] == 1:
                det_idx, valid, assigned_ignored = j, 1, True
        if valid == no_det and ig_gt[i] == 0:
            fn += 1
        elif valid != no_det and (ig_gt[i] == 1 or ig_det[det_idx] == 1):
            assigned[det_idx] = True
        elif valid != no_det:
            tp += 1
            v.append(dt.score[det_idx])
            if compute_aos:
                delta.append(gt.alpha[i] - dt.alpha[det_idx])
            assigned[det_idx] = True
    similarity = 0.0
    if compute_fp:
        for j in range(n_det):
            if not (assigned[j] or ig_det[j] in (-1, 1) or below[j]):
                fp += 1
        nstuff = 0
        for k in range(ov_dc.shape[1]):
            for j in range(n_det):
                if assigned[j] or ig_det[j] in (-1, 1) or below[j]:
                    continue
                if ov_dc[j, k] > min_ov:
                    assigned[j] = True
                    nstuff += 1
        fp -= nstuff
        if compute_aos:
            similarity = sum((1.0 + np.cos(x)) / 2.0 for x in delta) if (tp or fp) else -1
    return tp, fp, fn, similarity, v


def _ref_thresholds(v, n_gt):
    v = sorted(v, reverse=True)
    t, current = [], 0.0
    for i in range(len(v)):
        l_recall = (i + 1) / n_gt
        r_recall = (i + 2) / n_gt if i < len(v) - 1 else l_recall
        if (r_recall - current) < (current - l_recall) and i < len(v) - 1:
            continue
        t.append(v[i])
        current += 1.0 / 40.0
    return t


def _overlap_fn(metric):
    return {"bbox": iou_2d, "aos": iou_2d, "bev": iou_bev, "3d": iou_3d}[metric]


def _boxes(objs, metric):
    return objs.bbox if metric in ("bbox", "aos") else objs.boxes3d_camera


def _ref_ap(gts, dts, cls, d, metric, overlaps):
    min_ov = min_overlap(cls, metric, overlaps)
    fn_ = _overlap_fn(metric)
    aos = metric == "aos"
    frames = []
    v_all, n_total = [], 0
    for gt, dt in zip(gts, dts):
        ig_gt, ig_det, dc, n_gt = _ref_clean(gt, dt, cls, d)
        ov = fn_(_boxes(dt, metric), _boxes(gt, metric))
        ov_dc = fn_(_boxes(dt, metric), _boxes(gt, metric)[dc], criterion="a")
        frames.append((gt, dt, ig_gt, ig_det, ov, ov_dc))
        n_total += n_gt
        v_all += _ref_stats(ov, ov_dc, gt, dt, ig_gt, ig_det, min_ov, False)[4]
    thresholds = _ref_thresholds(v_all, n_total) if n_total else []
    prec = np.zeros(41)
    for k, thr in enumerate(thresholds):
        tp = fp = 0
        sim = 0.0
        for gt, dt, ig_gt, ig_det, ov, ov_dc in frames:
            a, b, _, s, _ = _ref_stats(ov, ov_dc, gt, dt, ig_gt, ig_det, min_ov, True, aos, thr)
            tp, fp = tp + a, fp + b
            if s != -1:
                sim += s
        if tp + fp:
            prec[k] = (sim if aos else tp) / (tp + fp)
    for k in range(len(thresholds)):
        prec[k] = prec[k:].max()
    return [prec[0::4].sum() / 11 * 100, prec[1:].sum() / 40 * 100]


NAMES = [
    "Car",
    "Car",
    "Car",
    "Van",
    "Pedestrian",
    "Pedestrian",
    "Person_sitting",
    "Cyclist",
    "DontCare",
]


def _scene(
    rng: np.random.Generator, n_frames: int
) -> tuple[list[KittiObjects], list[KittiObjects]]:
    """Crowded frames: boxes packed into a small area so detections overlap several objects."""
    gts, dts = [], []
    for f in range(n_frames):
        n = int(rng.integers(0, 8))
        names = rng.choice(NAMES, n)
        x1, y1 = rng.uniform(0, 120, n), rng.uniform(0, 60, n)
        bbox = np.column_stack([x1, y1, x1 + rng.uniform(20, 70, n), y1 + rng.uniform(15, 70, n)])
        dims = np.column_stack(
            [rng.uniform(1.4, 1.8, n), rng.uniform(1.5, 1.9, n), rng.uniform(3, 4.5, n)]
        )
        loc = np.column_stack(
            [rng.uniform(-3, 3, n), rng.uniform(1.5, 1.9, n), rng.uniform(10, 15, n)]
        )
        gt = KittiObjects(
            frame_id=f"{f:06d}",
            names=names,
            truncation=rng.choice([0.0, 0.1, 0.2, 0.4, 0.7], n),
            occlusion=rng.integers(0, 4, n),
            alpha=rng.uniform(-np.pi, np.pi, n),
            bbox=bbox,
            dimensions=dims,
            location=loc,
            rotation_y=rng.uniform(-np.pi, np.pi, n),
        )
        gts.append(gt)
        # detections: jittered copies (some duplicated, some of another class) + clutter
        src = np.flatnonzero(rng.random(n) < 0.8)
        src = np.concatenate([src, rng.choice(src, size=min(len(src), 2))]) if len(src) else src
        m_fp = int(rng.integers(0, 3))
        m = len(src) + m_fp
        d_names = np.concatenate([names[src], rng.choice(NAMES[:-1], m_fp)])
        swap = rng.random(m) < 0.15
        d_names[swap] = rng.choice(["Car", "Pedestrian", "Cyclist"], int(swap.sum()))
        d_names[d_names == "DontCare"] = "Car"
        d_bbox = np.concatenate(
            [
                bbox[src],
                bbox[rng.integers(0, max(n, 1), m_fp)]
                if n
                else np.tile([10.0, 10, 60, 60], (m_fp, 1)),
            ]
        ) + rng.normal(0, 6, (m, 4))
        d_dims = np.concatenate([dims[src], np.tile([1.6, 1.7, 4.0], (m_fp, 1))]) + rng.normal(
            0, 0.15, (m, 3)
        )
        d_loc = np.concatenate(
            [
                loc[src],
                np.column_stack(
                    [rng.uniform(-3, 3, m_fp), np.full(m_fp, 1.7), rng.uniform(10, 15, m_fp)]
                ),
            ]
        )
        d_loc = d_loc + rng.normal(0, 0.35, (m, 3))
        d_ry = np.concatenate([gt.rotation_y[src], rng.uniform(-np.pi, np.pi, m_fp)]) + rng.normal(
            0, 0.2, m
        )
        dts.append(
            KittiObjects(
                frame_id=f"{f:06d}",
                names=d_names,
                truncation=np.full(m, -1.0),
                occlusion=np.full(m, -1),
                alpha=np.concatenate([gt.alpha[src], rng.uniform(-np.pi, np.pi, m_fp)])
                + rng.normal(0, 0.3, m),
                bbox=d_bbox,
                dimensions=np.abs(d_dims),
                location=d_loc,
                rotation_y=d_ry,
                score=rng.integers(1, 10, m) / 10.0,  # ties on purpose
            )
        )
    return gts, dts


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("overlaps", ["strict", "loose"])
def test_vectorized_protocol_equals_literal_devkit_loops(seed: int, overlaps: str) -> None:
    rng = np.random.default_rng(seed)
    gts, dts = _scene(rng, 24)
    classes = ("Car", "Pedestrian", "Cyclist")
    result = evaluate_kitti_frames(gts, dts, classes=classes, overlaps=overlaps)
    compared = 0
    for cls in classes:
        for metric in ("bbox", "bev", "3d", "aos"):
            ap = result.ap[cls][metric]
            for d in range(3):
                ref = _ref_ap(gts, dts, cls, d, metric, overlaps)
                assert [ap.r11[d], ap.r40[d]] == pytest.approx(ref, abs=1e-9), (cls, metric, d)
                compared += ref[0] > 0
    assert compared > 10  # most curves are non-trivial


def test_crowded_scenes_really_have_competing_ground_truth() -> None:
    """Guard for the test above: detections overlapping several objects above 0.5 exist."""
    gts, dts = _scene(np.random.default_rng(0), 24)
    shared = 0
    for gt, dt in zip(gts, dts):
        if len(gt) and len(dt):
            shared += int(((iou_2d(dt.bbox, gt.bbox) > 0.5).sum(axis=1) > 1).sum())
    assert shared >= 5


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(1, 30).map(lambda k: k / 30), min_size=0, max_size=120),
    st.integers(1, 150),
)
def test_thresholds_equal_the_devkit_loop(scores: list[float], extra_gt: int) -> None:
    n_gt = len(scores) + extra_gt - 1 if scores else extra_gt
    got = kitti_thresholds(np.array(scores), n_gt)
    assert got.tolist() == _ref_thresholds(scores, n_gt)
    assert len(got) <= 41


def _one(frame_id: str, names, bbox, *, score=None, occlusion=None, truncation=None, loc=None):
    n = len(names)
    return KittiObjects(
        frame_id=frame_id,
        names=names,
        truncation=np.zeros(n) if truncation is None else truncation,
        occlusion=np.zeros(n, dtype=int) if occlusion is None else occlusion,
        alpha=np.zeros(n),
        bbox=np.array(bbox, dtype=float).reshape(n, 4),
        dimensions=np.tile([1.5, 1.6, 3.9], (n, 1)),
        location=np.array(loc, dtype=float)
        if loc is not None
        else np.column_stack([np.arange(n) * 5.0, np.full(n, 1.7), np.full(n, 20.0)]),
        rotation_y=np.zeros(n),
        score=score,
    )


def _tiled(gt: KittiObjects, dt: KittiObjects, n: int = 80):
    """n copies of one frame: the devkit needs >= 80 ground-truth objects before a perfect
    detector reaches 100 AP R40 (with fewer, getThresholds yields fewer than 41 steps)."""
    import dataclasses

    return (
        [dataclasses.replace(gt, frame_id=f"{i:06d}") for i in range(n)],
        [dataclasses.replace(dt, frame_id=f"{i:06d}") for i in range(n)],
    )


def test_a_single_object_gives_the_devkit_r40_quirk() -> None:
    gt = _one("0", ["Car"], [[0, 0, 100, 100]])
    dt = _one("0", ["Car"], [[0, 0, 100, 100]], score=[0.9])
    ap = evaluate_kitti_frames([gt], [dt], classes=["Car"], metrics=["bbox"]).ap["Car"]["bbox"]
    # one threshold only: precision 1 at recall step 0, nothing after
    assert ap.r11 == pytest.approx([100 / 11] * 3) and ap.r40 == [0.0, 0.0, 0.0]
    ap80 = evaluate_kitti_frames(*_tiled(gt, dt), classes=["Car"], metrics=["bbox"]).ap["Car"][
        "bbox"
    ]
    assert ap80.r40 == [100.0, 100.0, 100.0] and ap80.r11 == pytest.approx([100.0] * 3)


def test_neighbour_class_and_dontcare_are_neither_rewarded_nor_punished() -> None:
    box, van, dc = [0, 0, 100, 100], [200, 0, 300, 100], [400, 0, 500, 100]
    gt = _one("0", ["Car", "Van", "DontCare"], [box, van, dc])
    gt.location[2] = [-1000, -1000, -1000]
    gt.dimensions[2] = [-1, -1, -1]
    with_extra = _one(
        "0", ["Car", "Car", "Car"], [box, van, [410, 5, 490, 95]], score=[0.9, 0.8, 0.95]
    )
    with_extra.location[:2] = gt.location[:2]
    extra = evaluate_kitti_frames(*_tiled(gt, with_extra), classes=["Car"], metrics=["bbox", "bev"])
    # the detection of the Van and the one inside DontCare cost nothing in bbox
    assert extra.ap["Car"]["bbox"].r40 == [100.0, 100.0, 100.0]
    # BEV: the DontCare label has no 3D box, so the detection there is a false positive
    # (the C++ devkit tests DontCare with the metric's own overlap)
    assert extra.ap["Car"]["bev"].r40[0] == pytest.approx(50.0)
    # without the neighbour rule the Van detection would be a false positive too
    two = _one("0", ["Car", "Car"], [box, van], score=[0.9, 0.95])
    as_van = evaluate_kitti_frames(
        *_tiled(_one("0", ["Car", "Van"], [box, van]), two), classes=["Car"]
    )
    as_truck = evaluate_kitti_frames(
        *_tiled(_one("0", ["Car", "Truck"], [box, van]), two), classes=["Car"]
    )
    assert as_van.ap["Car"]["bbox"].r40[0] == 100.0
    assert as_truck.ap["Car"]["bbox"].r40[0] < 100.0


def test_detections_below_the_minimum_height_are_ignored() -> None:
    gt = _one("0", ["Car"], [[0, 0, 100, 100]])
    tiny = _one("0", ["Car", "Car"], [[0, 0, 100, 100], [300, 0, 340, 20]], score=[0.9, 0.95])
    result = evaluate_kitti_frames(*_tiled(gt, tiny), classes=["Car"], metrics=["bbox"])
    assert result.ap["Car"]["bbox"].r40 == [100.0, 100.0, 100.0]


def test_difficulty_filters_ground_truth() -> None:
    # one easy car and one moderately occluded car; only the occluded one is detected
    gt = _one("0", ["Car", "Car"], [[0, 0, 100, 100], [200, 0, 300, 100]], occlusion=[0, 1])
    dt = _one("0", ["Car"], [[200, 0, 300, 100]], score=[0.9])
    ap = evaluate_kitti_frames(*_tiled(gt, dt), classes=["Car"], metrics=["bbox"]).ap["Car"]["bbox"]
    assert ap.r40[0] == 0.0  # easy: the occluded car is ignored, its detection neither TP nor FP
    assert ap.r40[1] == pytest.approx(50.0)  # moderate: recall 1/2 at precision 1


def test_loose_overlaps_accept_what_strict_rejects() -> None:
    gt = _one("0", ["Car"], [[0, 0, 100, 100]])
    dt = _one("0", ["Car"], [[0, 0, 100, 100]], score=[0.9])
    dt.location[0, 0] += 1.2  # BEV IoU (3.9 - 1.2) / (3.9 + 1.2) = 0.53
    strict = evaluate_kitti_frames(*_tiled(gt, dt), classes=["Car"], overlaps="strict")
    loose = evaluate_kitti_frames(*_tiled(gt, dt), classes=["Car"], overlaps="loose")
    assert strict.ap["Car"]["bev"].r40 == [0.0, 0.0, 0.0]
    assert loose.ap["Car"]["bev"].r40 == [100.0, 100.0, 100.0]
    assert loose.ap["Car"]["bev"].min_overlap == 0.5 and strict.ap["Car"]["bev"].min_overlap == 0.7


def test_extra_classes_and_aos_switch() -> None:
    gt = _one("0", ["Truck", "Van"], [[0, 0, 100, 100], [200, 0, 300, 100]])
    dt = _one("0", ["Truck", "Van"], [[0, 0, 100, 100], [200, 0, 300, 100]], score=[0.9, 0.8])
    dt.location[:] = gt.location
    result = evaluate_kitti_frames(*_tiled(gt, dt), classes=["truck", "Van"])
    assert result.classes == ("Truck", "Van")
    assert result.ap["Truck"]["3d"].r40 == [100.0, 100.0, 100.0]
    assert result.ap["Van"]["aos"].r40 == [100.0, 100.0, 100.0]
    dt.alpha[0] = -10  # one invalid orientation: the devkit skips AOS for every class
    skipped = evaluate_kitti_frames([gt], [dt], classes=["Van"])
    assert skipped.ap["Van"]["aos"].r40 is None and "alpha = -10" in skipped.ap["Van"]["aos"].reason


def test_bad_arguments_are_clear_errors() -> None:
    gt = _one("0", ["Car"], [[0, 0, 100, 100]])
    dt = _one("1", ["Car"], [[0, 0, 100, 100]], score=[0.5])
    with pytest.raises(ValueError, match="frame order differs"):
        evaluate_kitti_frames([gt], [dt])
    with pytest.raises(ValueError, match="2 result frames"):
        evaluate_kitti_frames([gt], [dt, dt])
    same = _one("0", ["Car"], [[0, 0, 100, 100]], score=[0.5])
    with pytest.raises(ValueError, match="unknown class 'Bus'"):
        evaluate_kitti_frames([gt], [same], classes=["Bus"])
    with pytest.raises(ValueError, match="unknown metrics"):
        evaluate_kitti_frames([gt], [same], metrics=["2d"])
    with pytest.raises(ValueError, match="no scores"):
        evaluate_kitti_frames([gt], [gt])
