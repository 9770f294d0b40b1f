"""Hungarian matching of predictions to ground truth (one-to-one, scipy's
``linear_sum_assignment``).

Cost of query ``i`` for object ``j``:
``cost_class · focal(i, label_j) + cost_bbox · L1(box_i, box_j) - cost_giou · GIoU(box_i, box_j)``
with the focal classification cost ``α (1 - p)^γ (-log p) - (1 - α) p^γ (-log(1 - p))`` of the
sigmoid score ``p`` for the object's class. Published weights: class 2, L1 5, GIoU 2, α 0.25,
γ 2. Boxes are normalized cxcywh.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from cod_core.errors import NonFiniteOutputError

from .box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from .targets import DetectionTarget

__all__ = ["HungarianMatcher", "MatchIndices"]

MatchIndices = list[tuple[Tensor, Tensor]]
"""Per image ``(query_index (K,), target_index (K,))`` int64: query ``q[k]`` ↔ object ``t[k]``."""


class HungarianMatcher:
    """``matcher(logits (B, Q, C), boxes (B, Q, 4), targets, valid (B, Q) | None)``.

    Returns :data:`MatchIndices` with ``K = min(#valid queries, M_b)`` per image; queries
    marked invalid are never matched.
    """

    def __init__(
        self,
        *,
        cost_class: float = 2.0,
        cost_bbox: float = 5.0,
        cost_giou: float = 2.0,
        alpha: float = 0.25,
        gamma: float = 2.0,
    ) -> None:
        if cost_class == 0 and cost_bbox == 0 and cost_giou == 0:
            raise ValueError("HungarianMatcher: all costs are zero")
        self.cost_class = cost_class
        self.cost_bbox = cost_bbox
        self.cost_giou = cost_giou
        self.alpha = alpha
        self.gamma = gamma

    @torch.no_grad()
    def cost_matrix(self, logits: Tensor, boxes: Tensor, target: DetectionTarget) -> Tensor:
        """``(Q, C), (Q, 4), M objects -> (Q, M)`` matching cost for one image."""
        prob = logits.float().sigmoid()[:, target.labels]
        pos = self.alpha * (1 - prob) ** self.gamma * -(prob + 1e-8).log()
        neg = (1 - self.alpha) * prob**self.gamma * -(1 - prob + 1e-8).log()
        cost_l1 = torch.cdist(boxes.float(), target.boxes.float(), p=1)
        giou = generalized_box_iou(
            box_cxcywh_to_xyxy(boxes.float()), box_cxcywh_to_xyxy(target.boxes)
        )
        return self.cost_bbox * cost_l1 + self.cost_class * (pos - neg) - self.cost_giou * giou

    @torch.no_grad()
    def __call__(
        self,
        logits: Tensor,
        boxes: Tensor,
        targets: list[DetectionTarget],
        valid: Tensor | None = None,
    ) -> MatchIndices:
        out: MatchIndices = []
        device = logits.device
        for b, target in enumerate(targets):
            queries = torch.arange(logits.shape[1], device=device)
            if valid is not None:
                queries = queries[valid[b]]
            if len(target) == 0 or queries.numel() == 0:
                empty = torch.zeros(0, dtype=torch.int64, device=device)
                out.append((empty, empty.clone()))
                continue
            cost = self.cost_matrix(logits[b, queries], boxes[b, queries], target)
            cost = cost.cpu().numpy().astype(np.float64)
            if not np.isfinite(cost).all():  # scipy's own error would name no cause
                raise NonFiniteOutputError(
                    f"the matching cost of sample {b} is not finite: its logits or boxes are"
                )
            rows, cols = linear_sum_assignment(cost)
            out.append(
                (
                    queries[torch.as_tensor(rows, dtype=torch.int64, device=device)],
                    torch.as_tensor(cols, dtype=torch.int64, device=device),
                )
            )
        return out
