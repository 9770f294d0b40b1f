"""Rotated (bird's-eye-view) non-maximum suppression of LiDAR boxes.

Greedy NMS: boxes are visited by decreasing score (ties keep input order); a box is kept
unless a kept box overlaps it with rotated BEV IoU strictly greater than ``iou_threshold``.
Only pairs whose circumscribed circles meet are compared (see :mod:`.iou3d`), so the cost
follows the number of overlapping pairs rather than ``K²``.
"""

from __future__ import annotations

import numpy as np
import torch

from cod_detectors.ops.iou3d import BoxShapeError, _candidate_pairs, boxes_bev_intersection_paired

__all__ = ["multiclass_nms", "rotated_nms"]


def _suppression_pairs(boxes: torch.Tensor, iou_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j), i < j, of rows of ``boxes`` whose BEV IoU exceeds the threshold."""
    b64 = boxes[:, :7].detach().to(torch.float64)
    ii, jj = _candidate_pairs(b64, b64)
    upper = ii < jj
    ii, jj = ii[upper], jj[upper]
    if ii.numel() == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    inter = boxes_bev_intersection_paired(b64[ii], b64[jj])
    area = (b64[:, 3] * b64[:, 4]).abs()
    union = area[ii] + area[jj] - inter
    iou = torch.where(union > 0, inter / union.clamp(min=1e-300), torch.zeros_like(inter))
    hit = iou > iou_threshold
    return ii[hit].cpu().numpy(), jj[hit].cpu().numpy()


def rotated_nms(
    boxes: torch.Tensor,
    scores: torch.Tensor,
    iou_threshold: float,
    pre_max_size: int | None = None,
    post_max_size: int | None = None,
) -> torch.Tensor:
    """Greedy rotated NMS.

    Args:
        boxes: (K, 7) LiDAR boxes.
        scores: (K,) scores.
        iou_threshold: a box is suppressed by a kept one whose BEV IoU is greater than this.
        pre_max_size: only the highest-scoring ``pre_max_size`` boxes take part.
        post_max_size: at most this many boxes are kept.

    Returns:
        (K',) int64 indices into ``boxes``, by decreasing score.
    """
    if not isinstance(boxes, torch.Tensor) or boxes.dim() != 2 or boxes.shape[1] < 7:
        raise BoxShapeError(
            f"rotated_nms: boxes must be (K, 7), got {getattr(boxes, 'shape', None)}"
        )
    if scores.shape != (boxes.shape[0],):
        raise BoxShapeError(
            f"rotated_nms: scores must be ({boxes.shape[0]},), got {tuple(scores.shape)}"
        )
    device = boxes.device
    if boxes.shape[0] == 0:
        return torch.zeros(0, dtype=torch.long, device=device)
    order = torch.sort(scores.detach(), descending=True, stable=True).indices
    if pre_max_size is not None:
        order = order[: int(pre_max_size)]
    ii, jj = _suppression_pairs(boxes[order], float(iou_threshold))
    k = int(order.numel())
    suppressed = np.zeros(k, dtype=bool)
    if ii.size:
        by_first = np.argsort(ii, kind="stable")
        ii, jj = ii[by_first], jj[by_first]
        starts = np.searchsorted(ii, np.arange(k), side="left")
        ends = np.searchsorted(ii, np.arange(k), side="right")
        has = ends > starts
        for i in range(k):
            if suppressed[i] or not has[i]:
                continue
            suppressed[jj[starts[i] : ends[i]]] = True
    keep_sorted = np.flatnonzero(~suppressed)
    if post_max_size is not None:
        keep_sorted = keep_sorted[: int(post_max_size)]
    return order[torch.from_numpy(keep_sorted).to(device)]


def multiclass_nms(
    boxes: torch.Tensor,
    scores: torch.Tensor,
    labels: torch.Tensor,
    iou_threshold: float,
    pre_max_size: int | None = None,
    post_max_size: int | None = None,
) -> torch.Tensor:
    """:func:`rotated_nms` within each label separately.

    Args:
        boxes: (K, 7); scores: (K,); labels: (K,) int class of each box.
        pre_max_size: per class, the boxes taking part; post_max_size: in total, kept boxes.

    Returns:
        (K',) int64 indices into ``boxes`` by decreasing score over all classes.
    """
    if labels.shape != scores.shape:
        raise BoxShapeError(
            f"multiclass_nms: labels {tuple(labels.shape)} and scores {tuple(scores.shape)} differ"
        )
    kept = []
    for label in torch.unique(labels).tolist():
        idx = (labels == label).nonzero().squeeze(1)
        kept.append(idx[rotated_nms(boxes[idx], scores[idx], iou_threshold, pre_max_size)])
    if not kept:
        return torch.zeros(0, dtype=torch.long, device=boxes.device)
    keep = torch.cat(kept)
    keep = keep[torch.sort(scores[keep].detach(), descending=True, stable=True).indices]
    if post_max_size is not None:
        keep = keep[: int(post_max_size)]
    return keep
