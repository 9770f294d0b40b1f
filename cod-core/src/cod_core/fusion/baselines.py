"""The two baselines COD is compared with (DESIGN.md, "Methods compared").

- :func:`projection`: the 3D detector alone; each 3D box's 2D box is the min/max of its eight
  projected corners through ``calib_used``, clipped to the image.
- :func:`matching`: the 3D detector and a separately trained RT-DETR; projected 3D boxes and
  RT-DETR boxes are paired one-to-one by the Hungarian algorithm on 2D IoU (pairs below the
  threshold, or of different classes, are never made); a paired 3D box takes the RT-DETR
  box, an unpaired one keeps its projection.

Both return the same :class:`ConsistentDetections` as COD (original pixels). A detection whose
box projects nowhere into the image (or a sample without calibration) is dropped; the ids of
the others are their rows in the detector's output, so they stay unique.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from cod_core.geometry import boxes3d_to_boxes2d
from cod_core.rtdetr.box_ops import pairwise_box_iou
from cod_core.structures import Batch, ConsistentDetections, Detections2D, Detections3D

__all__ = ["match_boxes_by_iou", "matching", "projected_boxes", "projection"]


def projected_boxes(detections: Detections3D, batch: Batch, index: int) -> tuple[Tensor, Tensor]:
    """``(boxes2d (K, 4) original pixels, valid (K,))`` of sample ``index``'s detections
    through its ``calib_used``."""
    k = len(detections)
    device = detections.boxes.device
    calib = batch.calib_used[index]
    height, width = (int(v) for v in batch.original_sizes[index])
    size = (height, width) if height and width else (None if calib is None else calib.image_size)
    if calib is None or size is None or k == 0:
        return torch.zeros((k, 4), device=device), torch.zeros(k, dtype=torch.bool, device=device)
    boxes2d, valid = boxes3d_to_boxes2d(detections.boxes.detach().double(), calib, size)
    return boxes2d.float().to(device), valid.to(device)


def projection(detections3d: list[Detections3D], batch: Batch) -> list[ConsistentDetections]:
    """The projection baseline: per sample the detections that project into the image, each
    with its projected 2D box and its 3D score."""
    out = []
    for index, det in enumerate(detections3d):
        boxes2d, valid = projected_boxes(det, batch, index)
        rows = valid.nonzero().flatten()
        out.append(
            ConsistentDetections(
                boxes3d=det.boxes[rows].detach(),
                boxes2d=boxes2d[rows],
                scores=det.scores[rows].detach(),
                labels=det.labels[rows],
                ids=rows,
            )
        )
    return out


def match_boxes_by_iou(
    boxes_a: Tensor,
    labels_a: Tensor,
    boxes_b: Tensor,
    labels_b: Tensor,
    *,
    iou_threshold: float = 0.5,
) -> tuple[Tensor, Tensor]:
    """Hungarian pairs ``(index_a (K,), index_b (K,))`` maximizing the total 2D IoU between
    xyxy boxes; pairs of different labels or with IoU below ``iou_threshold`` are never made."""
    device = boxes_a.device
    empty = torch.zeros(0, dtype=torch.int64, device=device)
    if boxes_a.shape[0] == 0 or boxes_b.shape[0] == 0:
        return empty, empty.clone()
    iou, _union = pairwise_box_iou(boxes_a.float(), boxes_b.float().to(device))
    allowed = (iou >= iou_threshold) & (labels_a[:, None] == labels_b.to(device)[None, :])
    gain = torch.where(allowed, iou, torch.zeros_like(iou))
    rows, cols = linear_sum_assignment(gain.cpu().numpy().astype(np.float64), maximize=True)
    rows_t = torch.as_tensor(rows, dtype=torch.int64, device=device)
    cols_t = torch.as_tensor(cols, dtype=torch.int64, device=device)
    keep = allowed[rows_t, cols_t]
    return rows_t[keep], cols_t[keep]


def matching(
    detections3d: list[Detections3D],
    detections2d: list[Detections2D],
    batch: Batch,
    *,
    iou_threshold: float = 0.5,
    image_only_score_threshold: float = 0.3,
) -> list[ConsistentDetections]:
    """The matching baseline (see the module docstring). ``detections2d`` in original pixels
    (:class:`~cod_core.fusion.image_detector.ImageDetector`'s output). RT-DETR detections left
    unpaired with a score above ``image_only_score_threshold`` are the image-only ones."""
    if len(detections2d) != len(detections3d):
        raise ValueError(
            f"matching: {len(detections3d)} samples of 3D detections, {len(detections2d)} of 2D"
        )
    out = []
    for index, (det3d, det2d) in enumerate(zip(detections3d, detections2d)):
        projected, valid = projected_boxes(det3d, batch, index)
        rows = valid.nonzero().flatten()
        boxes2d = projected[rows].clone()
        labels = det3d.labels[rows]
        pair_a, pair_b = match_boxes_by_iou(
            boxes2d, labels, det2d.boxes, det2d.labels, iou_threshold=iou_threshold
        )
        boxes2d[pair_a] = det2d.boxes[pair_b].to(boxes2d)
        unpaired = torch.ones(len(det2d), dtype=torch.bool, device=det2d.boxes.device)
        unpaired[pair_b.to(unpaired.device)] = False
        unpaired &= det2d.scores > image_only_score_threshold
        out.append(
            ConsistentDetections(
                boxes3d=det3d.boxes[rows].detach(),
                boxes2d=boxes2d,
                scores=det3d.scores[rows].detach(),
                labels=labels,
                ids=rows,
                image_only=Detections2D(
                    boxes=det2d.boxes[unpaired],
                    scores=det2d.scores[unpaired],
                    labels=det2d.labels[unpaired],
                ),
            )
        )
    return out
