"""Consistency Precision (CP), as DESIGN.md defines it.

For each class and frame, result lines and ground-truth objects of that class are matched
one-to-one by the Hungarian algorithm on 3D IoU (KITTI camera-frame boxes): IoUs below
``iou_3d`` are set to zero first, the assignment maximizes the total IoU, and a pair left
with zero IoU is not a match. A matched pair is a True Consistent Detection (TCD) when the
2D IoU between the line's bbox and that object's ground-truth bbox is at least ``iou_2d``.
CP = TCD / ground-truth objects of the class; beside it the precision-form rate
TCD / result lines of the class (after the score threshold).

Options: a score threshold (lines with ``score < score_threshold`` are dropped) and a
difficulty filter (``easy``/``moderate``/``hard``: only ground truth within the KITTI
difficulty's occlusion, truncation and height limits is matched and counted).

Frames whose above-threshold IoU matrix pairs each line with at most one object and vice
versa are matched directly (the Hungarian optimum is then every such pair); the others go
through ``scipy.optimize.linear_sum_assignment`` on the frame's full matrix.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from cod_eval.iou import iou_2d_paired, iou_3d_paired
from cod_eval.kitti_classes import (
    DEFAULT_CLASSES,
    DIFFICULTIES,
    MAX_OCCLUSION,
    MAX_TRUNCATION,
    MIN_HEIGHT,
    normalize_classes,
)
from cod_eval.kitti_objects import KittiObjects
from cod_eval.object_table import ObjectTable, check_same_frames, within_frame_pairs
from cod_eval.results import CPClassResult, CPResult

__all__ = ["cp_class_counts", "evaluate_cp_frames"]


def _difficulty_mask(gt: ObjectTable, difficulty: str | None) -> np.ndarray:
    if difficulty is None:
        return np.ones(len(gt), dtype=bool)
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"unknown difficulty {difficulty!r}; use {', '.join(DIFFICULTIES)}")
    d = DIFFICULTIES.index(difficulty)
    height = gt.bbox[:, 3] - gt.bbox[:, 1]
    return (
        (gt.occlusion <= MAX_OCCLUSION[d])
        & (gt.truncation <= MAX_TRUNCATION[d])
        & (height > MIN_HEIGHT[d])
    )


def _hungarian_matches(
    frame: np.ndarray, gi: np.ndarray, di: np.ndarray, iou: np.ndarray, conflict_frames: np.ndarray
) -> np.ndarray:
    """Indices into the pair arrays of the Hungarian matches in ``conflict_frames``."""
    from scipy.optimize import linear_sum_assignment  # imported when first needed

    matched: list[np.ndarray] = []
    order = np.argsort(frame, kind="stable")
    frame_sorted = frame[order]
    for f in conflict_frames:
        lo, hi = np.searchsorted(frame_sorted, [f, f + 1])
        sel = order[lo:hi]
        gts, g_local = np.unique(gi[sel], return_inverse=True)
        dts, d_local = np.unique(di[sel], return_inverse=True)
        matrix = np.zeros((dts.size, gts.size))
        matrix[d_local, g_local] = iou[sel]
        rows, cols = linear_sum_assignment(matrix, maximize=True)
        good = matrix[rows, cols] > 0
        lookup = {(r, c): k for k, r, c in zip(sel, d_local, g_local)}
        matched.append(np.array([lookup[(r, c)] for r, c in zip(rows[good], cols[good])]))
    return np.concatenate(matched).astype(np.int64) if matched else np.zeros(0, dtype=np.int64)


def cp_class_counts(
    gt: ObjectTable,
    dt: ObjectTable,
    *,
    class_name: str,
    iou_3d: float,
    iou_2d: float,
    score_threshold: float | None,
    difficulty: str | None,
) -> CPClassResult:
    """CP counts of one class over all frames of the two tables."""
    gt_idx = np.flatnonzero(gt.is_class(class_name) & _difficulty_mask(gt, difficulty))
    dt_mask = dt.is_class(class_name)
    if score_threshold is not None:
        dt_mask &= dt.score >= score_threshold
    dt_idx = np.flatnonzero(dt_mask)
    ia, ib = within_frame_pairs(dt.frame[dt_idx], gt.frame[gt_idx], gt.n_frames)
    di, gi = dt_idx[ia], gt_idx[ib]
    iou = iou_3d_paired(dt.boxes3d[di], gt.boxes3d[gi])
    keep = (iou >= iou_3d) & (iou > 0)
    di, gi, iou = di[keep], gi[keep], iou[keep]
    frame = dt.frame[di]

    det_count = np.bincount(di, minlength=len(dt))[di]
    gt_count = np.bincount(gi, minlength=len(gt))[gi]
    conflict = (det_count > 1) | (gt_count > 1)
    conflict_frames = np.unique(frame[conflict])
    direct = np.flatnonzero(~np.isin(frame, conflict_frames))
    solved = _hungarian_matches(frame, gi, di, iou, conflict_frames)
    matches = np.concatenate([direct, solved])

    iou2 = iou_2d_paired(dt.bbox[di[matches]], gt.bbox[gi[matches]])
    return CPClassResult(
        class_name=class_name,
        gt=int(gt_idx.size),
        results=int(dt_idx.size),
        matched_3d=int(matches.size),
        tcd=int((iou2 >= iou_2d).sum()),
    )


def evaluate_cp_frames(
    gt: Sequence[KittiObjects],
    dt: Sequence[KittiObjects],
    *,
    classes: Sequence[str] = DEFAULT_CLASSES,
    iou_3d: float = 0.5,
    iou_2d: float = 0.5,
    score_threshold: float | None = None,
    difficulty: str | None = None,
    frames_without_results: int = 0,
    messages: Sequence[str] = (),
) -> CPResult:
    """Consistency Precision of result frames ``dt`` against ground truth ``gt`` (same order)."""
    check_same_frames(gt, dt)
    for name, value in (("iou_3d", iou_3d), ("iou_2d", iou_2d)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must lie in [0, 1], got {value}")
    if score_threshold is not None and not math.isfinite(score_threshold):
        raise ValueError(f"score_threshold must be a finite number, got {float(score_threshold)}")
    classes = normalize_classes(classes)
    gt_table = ObjectTable.from_frames(gt)
    dt_table = ObjectTable.from_frames(dt)
    per_class = {
        c: cp_class_counts(
            gt_table,
            dt_table,
            class_name=c,
            iou_3d=iou_3d,
            iou_2d=iou_2d,
            score_threshold=score_threshold,
            difficulty=difficulty,
        )
        for c in classes
    }
    return CPResult(
        classes=classes,
        per_class=per_class,
        iou_3d=iou_3d,
        iou_2d=iou_2d,
        score_threshold=score_threshold,
        difficulty=difficulty,
        n_frames=len(gt),
        frames_without_results=frames_without_results,
        messages=list(messages) + _no_truth_notes(per_class, difficulty),
    )


def _no_truth_notes(per_class: Mapping[str, CPClassResult], difficulty: str | None) -> list[str]:
    """One note per class without a ground-truth object: its CP (tcd / gt) is undefined and
    written as 0, as the KITTI AP of such a class is."""
    at = "" if difficulty is None else f" at {difficulty} difficulty"
    return [
        f"{c}: no ground-truth objects{at}, so its CP is 0 (undefined)"
        for c, counts in per_class.items()
        if counts.gt == 0
    ]
