"""Rotated (bird's-eye-view) non-maximum suppression of LiDAR boxes.

Greedy NMS: boxes are visited by decreasing score (ties keep input order); a box is kept
unless a kept box overlaps it with rotated BEV IoU strictly greater than ``iou_threshold``.
The loop runs once per kept box and compares it with the boxes still in play, computing the
exact IoU only for those whose circumscribed circle meets its own, so the cost is about
``kept × K`` cheap tests plus the overlapping pairs.
"""

from __future__ import annotations

import torch

from cod_detectors.ops.iou3d import BoxShapeError, boxes_bev_intersection_paired

__all__ = ["multiclass_nms", "rotated_nms"]


def _iou_one_to_many(box: torch.Tensor, others: torch.Tensor) -> torch.Tensor:
    """BEV IoU (float64) of one box (7,) with boxes (R, 7); only circle-overlapping pairs computed."""
    out = others.new_zeros(others.shape[0])
    reach = 0.5 * (torch.hypot(box[3], box[4]) + torch.hypot(others[:, 3], others[:, 4]))
    near = torch.hypot(others[:, 0] - box[0], others[:, 1] - box[1]) <= reach * (1 + 1e-9)
    idx = near.nonzero().squeeze(1)
    if idx.numel():
        cand = others[idx]
        inter = boxes_bev_intersection_paired(box.expand(idx.numel(), 7), cand)
        union = (box[3] * box[4]).abs() + (cand[:, 3] * cand[:, 4]).abs() - inter
        out[idx] = torch.where(union > 0, inter / union.clamp(min=1e-300), torch.zeros_like(inter))
    return out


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
    # Greedy: take the best remaining box, drop the remaining ones it overlaps, repeat. The
    # loop runs once per kept box; each pass compares one box with the remaining ones.
    sorted_boxes = boxes[order][:, :7].detach().to(torch.float64)
    remaining = torch.arange(order.numel(), device=device)
    limit = order.numel() if post_max_size is None else int(post_max_size)
    kept: list[int] = []
    while remaining.numel() and len(kept) < limit:
        current = int(remaining[0])
        kept.append(current)
        rest = remaining[1:]
        if rest.numel() == 0:
            break
        iou = _iou_one_to_many(sorted_boxes[current], sorted_boxes[rest])
        remaining = rest[iou <= float(iou_threshold)]
    keep_sorted = torch.tensor(kept, dtype=torch.long, device=device)
    return order[keep_sorted]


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
