"""Axis-aligned 2D box operations (pure torch).

Box formats
-----------
- ``cxcywh``: ``(cx, cy, w, h)``, centre and size; RT-DETR predicts and matches boxes in this
  format normalized by the input image size (so in ``[0, 1]``).
- ``xyxy``: ``(x1, y1, x2, y2)``, top-left and bottom-right corners, same units.

All functions take tensors of shape ``(..., 4)``; the pairwise ones take ``(N, 4)`` and
``(M, 4)`` and return ``(N, M)``. Area, IoU and GIoU live in :mod:`cod_core.geometry.aligned_iou`
(the one axis-aligned IoU of COD) and are re-exported here.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cod_core.geometry.aligned_iou import (
    box_area,
    elementwise_box_iou,
    elementwise_generalized_box_iou,
    generalized_box_iou,
    pairwise_box_iou,
)

__all__ = [
    "box_area",
    "box_cxcywh_to_xyxy",
    "box_xyxy_to_cxcywh",
    "elementwise_box_iou",
    "elementwise_generalized_box_iou",
    "generalized_box_iou",
    "inverse_sigmoid",
    "pairwise_box_iou",
]


def box_cxcywh_to_xyxy(boxes: Tensor) -> Tensor:
    """``(..., 4)`` cxcywh -> ``(..., 4)`` xyxy."""
    cx, cy, w, h = boxes.unbind(-1)
    return torch.stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], dim=-1)


def box_xyxy_to_cxcywh(boxes: Tensor) -> Tensor:
    """``(..., 4)`` xyxy -> ``(..., 4)`` cxcywh."""
    x1, y1, x2, y2 = boxes.unbind(-1)
    return torch.stack([(x1 + x2) * 0.5, (y1 + y2) * 0.5, x2 - x1, y2 - y1], dim=-1)


def inverse_sigmoid(x: Tensor, eps: float = 1e-5) -> Tensor:
    """``log(x / (1 - x))`` with ``x`` clipped to ``[0, 1]`` and both terms to ``>= eps``."""
    x = x.clamp(min=0.0, max=1.0)
    return torch.log(x.clamp(min=eps) / (1.0 - x).clamp(min=eps))
