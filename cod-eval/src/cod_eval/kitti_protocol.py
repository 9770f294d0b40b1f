"""The official KITTI object protocol (``evaluate_object.cpp`` of devkit_object), vectorized.

For each class and difficulty the devkit marks ground truth and detections (``cleanData``):

- ground truth of the class counts (0) unless occluded, truncated or too small for the
  difficulty, in which case it is ignored (1); ground truth of the neighbour class (Van for
  Car, Person_sitting for Pedestrian) is ignored (1); everything else is skipped (-1);
- a detection lower than the difficulty's minimum height is ignored (1) whatever its
  class; else it counts (0) if of the class and is skipped (-1) otherwise.

Then it collects the scores of the first-pass true positives, picks up to 41 score
thresholds spread over recall (``getThresholds``), counts TP/FP/FN at each, and takes
precision (and orientation similarity for AOS) with its running maximum. AP R11 averages
points 0, 4, …, 40; AP R40 points 1…40.

Where the widely used Python port (``kitti_object_eval_python`` of second/OpenPCDet/mmdet3d)
differs from the C++ devkit, this module follows the C++ and says so at the place:
DontCare areas on every metric (:func:`_dontcare_hits`), ground-truth height without
``abs`` (:func:`_ignored_gt`), detection height truncated to an integer
(:func:`_ignored_det`), the AOS switch (:func:`_compute_aos`).

Where the C++ (and the port) would read a line and silently lower the AP, COD's file
readers refuse it instead, so it never reaches this module from disk: an inverted 2D box
(``x1 > x2`` or ``y1 > y2``), which ``boxoverlap`` gives zero overlap with everything
(:func:`cod_eval.kitti_columns.inverted_box_rows`). In-memory frames
(:class:`~cod_eval.kitti_objects.KittiObjects`) keep the devkit's behaviour.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cod_eval.kitti_classes import (
    DEFAULT_CLASSES,
    DIFFICULTIES,
    MAX_OCCLUSION,
    MAX_TRUNCATION,
    METRICS,
    MIN_HEIGHT,
    NEIGHBOUR_CLASSES,
    min_overlap,
    normalize_classes,
)
from cod_eval.kitti_matching import Candidates, first_pass_scores, second_pass_counts
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_overlaps import PairOverlaps, dontcare_overlaps, pair_overlaps
from cod_eval.object_table import ObjectTable, check_same_frames
from cod_eval.results import N_SAMPLE_PTS, KittiResult, MetricAP, PRCurve

__all__ = ["evaluate_kitti_frames", "kitti_thresholds"]


def kitti_thresholds(scores: np.ndarray, n_gt: int) -> np.ndarray:
    """The devkit's ``getThresholds``: scores at (about) linearly spaced recall steps.

    Walks the scores in descending order and keeps a score when its recall is the best
    approximation of the next of the 41 recall steps; the step counter is accumulated by
    repeated addition of 1/40 exactly as in the C++ (same floating-point values).
    """
    v = np.sort(np.asarray(scores, dtype=np.float64))[::-1]
    n = v.shape[0]
    if n == 0 or n_gt <= 0:
        return np.zeros((0,))
    i = np.arange(n)
    l_recall = (i + 1) / float(n_gt)
    r_recall = np.where(i < n - 1, (i + 2) / float(n_gt), l_recall)
    not_last = i < n - 1
    out = []
    current = 0.0
    start = 0
    step = 1.0 / (N_SAMPLE_PTS - 1.0)
    while start < n:
        skip = ((r_recall[start:] - current) < (current - l_recall[start:])) & not_last[start:]
        k = start + int(np.argmax(~skip))  # the last score is never skipped
        out.append(v[k])
        current += step
        start = k + 1
    return np.array(out)


def _ignored_gt(gt: ObjectTable, class_name: str, difficulty: int) -> np.ndarray:
    """(n_gt,) int8: 0 counts, 1 ignored, -1 not of this class (devkit ``cleanData``)."""
    valid = gt.is_class(class_name)
    neighbour = NEIGHBOUR_CLASSES.get(class_name)
    is_neighbour = gt.is_class(neighbour) if neighbour else np.zeros(len(gt), dtype=bool)
    # C++: height = y2 - y1 (no abs; the Python port takes abs) and "height <= MIN_HEIGHT"
    height = gt.bbox[:, 3] - gt.bbox[:, 1]
    hard = (
        (gt.occlusion > MAX_OCCLUSION[difficulty])
        | (gt.truncation > MAX_TRUNCATION[difficulty])
        | (height <= MIN_HEIGHT[difficulty])
    )
    out = np.full(len(gt), -1, dtype=np.int8)
    out[is_neighbour | (valid & hard)] = 1
    out[valid & ~hard] = 0
    return out


def _ignored_det(dt: ObjectTable, class_name: str, difficulty: int) -> np.ndarray:
    """(n_det,) int8: 0 counts, 1 too small (any class), -1 other class."""
    # C++: "int32_t height = fabs(y1 - y2)" truncates to an integer before "< MIN_HEIGHT"
    # (the Python port compares the float; for an integer minimum both agree).
    height = np.trunc(np.abs(dt.bbox[:, 1] - dt.bbox[:, 3]))
    out = np.where(dt.is_class(class_name), 0, -1).astype(np.int8)
    out[height < MIN_HEIGHT[difficulty]] = 1
    return out


def _dontcare_hits(dc_overlap: dict[str, np.ndarray], metric: str, threshold: float) -> np.ndarray:
    """Detections inside a DontCare area for ``metric``.

    C++ ``computeStatistics`` tests every metric with that metric's own overlap function
    (``boxoverlap(det, dc, 0)``); the Python port only does so for bbox. KITTI DontCare
    labels carry no 3D box (-1 sizes, -1000 location), so for BEV/3D the overlap is 0
    unless a DontCare label does carry one.
    """
    return dc_overlap[metric] > threshold


def _compute_aos(dt: ObjectTable) -> bool:
    """C++: AOS is computed unless *some* detection has alpha == -10 (the Python port
    looks at the first detection only)."""
    return not bool((dt.alpha == -10).any())


def _provides(dt: ObjectTable, class_name: str, metric: str) -> tuple[bool, bool]:
    """(has detections of the class, some of them provide ``metric``) as in ``loadDetections``."""
    mine = dt.is_class(class_name)
    if not mine.any():
        return False, False
    x, y, z, h, w, l = (dt.boxes3d[mine, k] for k in range(6))
    if metric in ("bbox", "aos"):
        ok = dt.bbox[mine, 0] >= 0
    elif metric == "bev":
        ok = (x != -1000) & (z != -1000) & (w > 0) & (l > 0)
    else:
        ok = (x != -1000) & (y != -1000) & (z != -1000) & (h > 0) & (w > 0) & (l > 0)
    return True, bool(ok.any())


def _curve(
    pairs: PairOverlaps,
    metric: str,
    threshold: float,
    gt: ObjectTable,
    dt: ObjectTable,
    ig_gt: np.ndarray,
    ig_det: np.ndarray,
    dc_hit: np.ndarray,
    with_aos: bool,
) -> tuple[PRCurve, PRCurve | None]:
    ov = pairs.overlap[metric]
    keep = (ov > threshold) & (ig_gt[pairs.gt] != -1) & (ig_det[pairs.det] != -1)
    cand = Candidates(gt=pairs.gt[keep], det=pairs.det[keep], overlap=ov[keep])
    n_gt = int((ig_gt == 0).sum())
    scores = first_pass_scores(cand, gt_frame=gt.frame, ig_gt=ig_gt, ig_det=ig_det, score=dt.score)
    thresholds = kitti_thresholds(scores, n_gt)
    counts = second_pass_counts(
        cand,
        thresholds=thresholds,
        gt_frame=gt.frame,
        ig_gt=ig_gt,
        ig_det=ig_det,
        score=dt.score,
        dc_hit=dc_hit,
        gt_alpha=gt.alpha if with_aos else None,
        det_alpha=dt.alpha if with_aos else None,
    )
    tp, fp, fn = (counts[k].astype(np.float64) for k in ("tp", "fp", "fn"))
    k = thresholds.shape[0]
    precision = np.zeros(N_SAMPLE_PTS)
    recall = np.zeros(N_SAMPLE_PTS)
    aos = np.zeros(N_SAMPLE_PTS)
    np.divide(tp, tp + fp, out=precision[:k], where=(tp + fp) > 0)
    np.divide(tp, tp + fn, out=recall[:k], where=(tp + fn) > 0)
    np.divide(counts["similarity"], tp + fp, out=aos[:k], where=(tp + fp) > 0)
    # running maximum towards higher recall ("max_{i..end}")
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    aos = np.maximum.accumulate(aos[::-1])[::-1]
    det_curve = PRCurve(precision=precision, recall=recall, thresholds=thresholds, n_gt=n_gt)
    aos_curve = (
        PRCurve(precision=aos, recall=recall, thresholds=thresholds, n_gt=n_gt)
        if with_aos
        else None
    )
    return det_curve, aos_curve


def _check_frames(gt: Sequence[KittiObjects], dt: Sequence[KittiObjects]) -> None:
    check_same_frames(gt, dt)
    for d in dt:
        if d.score is None:
            raise ValueError(f"result frame {d.frame_id!r} has no scores (16th column)")


def _few_gt_notes(ap: dict[str, dict[str, MetricAP]]) -> list[str]:
    """One note per class with a difficulty holding fewer ground-truth objects than the
    41 recall steps need (below that even perfect detections score under 100 AP)."""
    notes = []
    for cls, per_metric in ap.items():
        curves = next((m.curves for m in per_metric.values() if m.curves is not None), None)
        if curves is None:
            continue
        counts = [c.n_gt for c in curves]
        if not any(counts):
            notes.append(f"{cls}: no ground-truth objects, so its AP is 0 (it still counts in mAP)")
            continue
        short = [(d, n) for d, n in zip(DIFFICULTIES, counts) if n < N_SAMPLE_PTS]
        if short:
            listed = ", ".join(f"{d} {n}" for d, n in short)
            notes.append(
                f"{cls}: few ground-truth objects ({listed}); AP samples {N_SAMPLE_PTS} recall "
                f"steps, so with fewer than {N_SAMPLE_PTS} objects in a difficulty even perfect "
                "detections score under 100 there"
            )
    return notes


def evaluate_kitti_frames(
    gt: Sequence[KittiObjects],
    dt: Sequence[KittiObjects],
    *,
    classes: Sequence[str] = DEFAULT_CLASSES,
    metrics: Sequence[str] = METRICS,
    overlaps: str = "strict",
    frames_without_results: int = 0,
    messages: Sequence[str] = (),
) -> KittiResult:
    """KITTI AP of result frames ``dt`` against ground-truth frames ``gt`` (same order).

    ``classes`` from Car, Pedestrian, Cyclist, Van, Truck, Person_sitting; ``metrics`` from
    bbox, bev, 3d, aos; ``overlaps`` "strict" (0.7/0.5/0.5 on every metric) or "loose".
    """
    _check_frames(gt, dt)
    classes = normalize_classes(classes)
    unknown = [m for m in metrics if m not in METRICS]
    if unknown:
        raise ValueError(f"unknown metrics {unknown}; use {', '.join(METRICS)}")
    metrics = tuple(m for m in METRICS if m in set(metrics))
    gt_table = ObjectTable.from_frames(gt)
    dt_table = ObjectTable.from_frames(dt)
    box_metrics = {"bbox" if m == "aos" else m for m in metrics}
    gt_classes = set(classes) | {NEIGHBOUR_CLASSES[c] for c in classes if c in NEIGHBOUR_CLASSES}
    pairs = pair_overlaps(gt_table, dt_table, gt_classes=gt_classes, metrics=box_metrics)
    dc_overlap = dontcare_overlaps(gt_table, dt_table, metrics=box_metrics)
    compute_aos = _compute_aos(dt_table)

    ap: dict[str, dict[str, MetricAP]] = {}
    ground_truth: dict[str, list[int]] = {}
    for cls in classes:
        ap[cls] = {}
        ground_truth[cls] = []
        per_metric: dict[str, list[PRCurve]] = {m: [] for m in metrics}
        flags = {m: _provides(dt_table, cls, m) for m in metrics}
        for difficulty in range(3):
            ig_gt = _ignored_gt(gt_table, cls, difficulty)
            ground_truth[cls].append(int((ig_gt == 0).sum()))
            ig_det = _ignored_det(dt_table, cls, difficulty)
            for metric in sorted(box_metrics, key=METRICS.index):
                thr = min_overlap(cls, metric, overlaps)
                want_aos = metric == "bbox" and "aos" in metrics and compute_aos
                dc_hit = _dontcare_hits(dc_overlap, metric, thr)
                det_curve, aos_curve = _curve(
                    pairs, metric, thr, gt_table, dt_table, ig_gt, ig_det, dc_hit, want_aos
                )
                if metric in per_metric:
                    per_metric[metric].append(det_curve)
                if aos_curve is not None:
                    per_metric["aos"].append(aos_curve)
        for metric in metrics:
            has_class, provided = flags[metric]
            reason = None
            if metric == "aos" and not compute_aos:
                reason = "some detection has alpha = -10 (devkit skips AOS)"
            elif has_class and not provided:
                reason = f"no {cls} detection provides {metric} fields (devkit skips it)"
            curves = tuple(per_metric[metric]) if reason is None else None
            ap[cls][metric] = MetricAP(
                class_name=cls,
                metric=metric,
                min_overlap=min_overlap(cls, metric, overlaps),
                curves=curves,  # type: ignore[arg-type]
                reason=reason,
            )
    return KittiResult(
        classes=classes,
        metrics=metrics,
        overlaps=overlaps,
        ap=ap,
        n_frames=len(gt),
        frames_without_results=frames_without_results,
        messages=list(messages) + _few_gt_notes(ap),
        ground_truth=ground_truth,
    )
