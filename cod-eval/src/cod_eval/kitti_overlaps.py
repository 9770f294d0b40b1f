"""Overlaps between ground truth and detections of the same frame, for all frames at once.

``pair_overlaps`` computes, for every ground-truth object of an evaluated class (or a
neighbour class) and every detection of the same frame, the bbox, BEV and 3D overlap
(``"union"`` criterion), keeping the pairs with a positive overlap in some metric.
``dontcare_overlaps`` gives each detection its largest overlap with a DontCare region of its
frame under the devkit's criterion 0 (intersection over the detection's own area/volume),
computed with the metric's own overlap function as ``evaluate_object.cpp`` does.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cod_eval.iou import bev_intersection_paired, iou_2d_paired, iou_3d_paired
from cod_eval.object_table import ObjectTable, within_frame_pairs

__all__ = ["PairOverlaps", "dontcare_overlaps", "pair_overlaps"]

_BOX_METRICS = ("bbox", "bev", "3d")


@dataclass(kw_only=True, eq=False)
class PairOverlaps:
    """Candidate pairs ordered by (gt, det): global indices and per-metric overlaps (P,)."""

    gt: np.ndarray
    det: np.ndarray
    overlap: dict[str, np.ndarray]


def _overlaps(
    a: ObjectTable,
    ia: np.ndarray,
    b: ObjectTable,
    ib: np.ndarray,
    metrics: Iterable[str],
    criterion,
) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    metrics = set(metrics)
    if "bbox" in metrics:
        out["bbox"] = iou_2d_paired(a.bbox[ia], b.bbox[ib], criterion=criterion)
    if metrics & {"bev", "3d"}:
        boxes_a, boxes_b = a.boxes3d[ia], b.boxes3d[ib]
        inter = bev_intersection_paired(boxes_a, boxes_b)
        if "bev" in metrics:
            area_a = np.abs(boxes_a[:, 4] * boxes_a[:, 5])
            area_b = np.abs(boxes_b[:, 4] * boxes_b[:, 5])
            denom = area_a + area_b - inter if criterion == "union" else area_a
            out["bev"] = np.divide(inter, denom, out=np.zeros_like(inter), where=denom > 0)
        if "3d" in metrics:
            out["3d"] = iou_3d_paired(boxes_a, boxes_b, criterion=criterion, bev_inter=inter)
    return out


def pair_overlaps(
    gt: ObjectTable, dt: ObjectTable, *, gt_classes: Iterable[str], metrics: Iterable[str]
) -> PairOverlaps:
    """Overlaps of ground truth of ``gt_classes`` (lower case) with all same-frame detections."""
    metrics = [m for m in _BOX_METRICS if m in set(metrics)]
    wanted = np.isin(gt.names, [c.lower() for c in gt_classes])
    gt_idx = np.flatnonzero(wanted)
    ia, ib = within_frame_pairs(gt.frame[gt_idx], dt.frame, gt.n_frames)
    gi = gt_idx[ia]
    values = _overlaps(dt, ib, gt, gi, metrics, "union")
    keep = np.zeros(gi.shape[0], dtype=bool)
    for v in values.values():
        keep |= v > 0
    return PairOverlaps(gt=gi[keep], det=ib[keep], overlap={m: v[keep] for m, v in values.items()})


def dontcare_overlaps(
    gt: ObjectTable, dt: ObjectTable, *, metrics: Iterable[str]
) -> dict[str, np.ndarray]:
    """(n_det,) largest criterion-0 overlap of each detection with its frame's DontCare areas."""
    metrics = [m for m in _BOX_METRICS if m in set(metrics)]
    dc_idx = np.flatnonzero(gt.is_class("DontCare"))
    idet, idc = within_frame_pairs(dt.frame, gt.frame[dc_idx], gt.n_frames)
    values = _overlaps(dt, idet, gt, dc_idx[idc], metrics, "a")
    out = {}
    for m, v in values.items():
        best = np.zeros(len(dt))
        np.maximum.at(best, idet, v)
        out[m] = best
    return out
