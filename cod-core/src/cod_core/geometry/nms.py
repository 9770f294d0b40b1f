"""Rotated (bird's-eye-view) non-maximum suppression of LiDAR boxes ``(x, y, z, dx, dy, dz, yaw)``.

Greedy NMS: boxes are visited by decreasing score (ties keep input order); a box is kept
unless a kept box overlaps it with rotated BEV IoU strictly greater than ``iou_threshold``.

The pass runs over blocks of 256 ranks, with a fixed number of host-device synchronisations
per block and none per kept box: the block's boxes are first tested, in one batch on the
device, against every box kept so far (dropping those a kept box overlaps); the overlapping
pairs among the block's survivors are then computed in one batch, copied to the host, and the
greedy order is resolved there. Exact IoUs are computed only for pairs whose circumscribed
circles meet (:func:`~cod_core.geometry.rotated_iou.boxes_bev_intersection_paired`), and the
result is exactly that of one greedy pass over all boxes.
"""

from __future__ import annotations

import numpy as np
import torch

from cod_core.geometry.rotated_iou import (
    BoxShapeError,
    boxes_bev_intersection_paired,
    candidate_pairs,
)

__all__ = ["multiclass_nms", "overlap_pairs", "rotated_nms", "suppressing_pairs"]

#: ranks resolved per step of the greedy pass (one host copy of the overlapping pairs per step)
_BLOCK = 256


def overlap_pairs(
    a: torch.Tensor, b: torch.Tensor, iou_threshold: float, *, upper: bool = False
) -> torch.Tensor:
    """Pairs ``(i, j)`` of boxes ``a`` (N, 7) and ``b`` (M, 7) whose BEV IoU exceeds the threshold.

    The IoU is computed with ``a[i]`` first, as the greedy pass compares a kept box with a
    lower-ranked one. ``upper`` keeps only ``i < j`` (``a`` and ``b`` the same boxes). Returns
    ``(P, 2)`` int64 on the boxes' device, ordered by ``i`` then ``j``. A negative threshold
    makes every pair overlapping (IoU 0 exceeds it).
    """
    a64 = a[:, :7].detach().to(torch.float64)
    b64 = b[:, :7].detach().to(torch.float64)
    if iou_threshold < 0:
        n, m = a64.shape[0], b64.shape[0]
        if upper:
            return torch.triu_indices(n, m, offset=1, device=a.device).T
        grid = torch.meshgrid(
            torch.arange(n, device=a.device), torch.arange(m, device=a.device), indexing="ij"
        )
        return torch.stack([g.reshape(-1) for g in grid], dim=1)
    ii, jj = candidate_pairs(a64, b64)
    if upper:
        keep = ii < jj
        ii, jj = ii[keep], jj[keep]
    if ii.numel() == 0:
        return torch.zeros((0, 2), dtype=torch.long, device=a.device)
    pa, pb = a64[ii], b64[jj]
    inter = boxes_bev_intersection_paired(pa, pb)
    union = (pa[:, 3] * pa[:, 4]).abs() + (pb[:, 3] * pb[:, 4]).abs() - inter
    iou = torch.where(union > 0, inter / union.clamp(min=1e-300), torch.zeros_like(inter))
    over = iou > float(iou_threshold)
    return torch.stack([ii[over], jj[over]], dim=1)


def suppressing_pairs(sorted_boxes: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Pairs ``(i, j)``, ``i < j``, of score-sorted boxes (K, 7) whose BEV IoU exceeds the
    threshold: ``(P, 2)`` int64 ordered by ``i`` then ``j``."""
    return overlap_pairs(sorted_boxes, sorted_boxes, iou_threshold, upper=True)


def _greedy_keep(num_boxes: int, pairs: np.ndarray, limit: int) -> list[int]:
    """Greedy pass over ranks ``0..num_boxes-1`` with the suppressing ``pairs`` (P, 2), sorted."""
    starts = np.searchsorted(pairs[:, 0], np.arange(num_boxes), side="left")
    ends = np.searchsorted(pairs[:, 0], np.arange(num_boxes), side="right")
    suppressed = np.zeros(num_boxes, dtype=bool)
    kept: list[int] = []
    for i in range(num_boxes):
        if suppressed[i]:
            continue
        kept.append(i)
        if len(kept) >= limit:
            break
        suppressed[pairs[starts[i] : ends[i], 1]] = True
    return kept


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
        (K',) int64 indices into ``boxes``, by decreasing score, on the boxes' device.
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
    limit = order.numel() if post_max_size is None else int(post_max_size)
    thr = float(iou_threshold)
    sorted_boxes = boxes[order][:, :7].detach().to(torch.float64)
    kept = torch.zeros(0, dtype=torch.long, device=device)  # ranks into ``order``
    for start in range(0, order.numel(), _BLOCK):
        room = limit - kept.numel()
        if room <= 0:
            break
        block = torch.arange(start, min(order.numel(), start + _BLOCK), device=device)
        if kept.numel():
            hit = overlap_pairs(sorted_boxes[kept], sorted_boxes[block], thr)
            alive = torch.ones(block.numel(), dtype=torch.bool, device=device)
            alive[hit[:, 1]] = False
            block = block[alive]
        if block.numel() == 0:
            continue
        inner = suppressing_pairs(sorted_boxes[block], thr).cpu().numpy()
        local = _greedy_keep(block.numel(), inner, room)
        kept = torch.cat([kept, block[torch.as_tensor(local, dtype=torch.long, device=device)]])
    return order[kept]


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
