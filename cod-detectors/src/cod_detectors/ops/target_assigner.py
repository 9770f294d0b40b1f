"""Anchor target assignment by nearest-BEV IoU with per-class thresholds (SECOND / PointPillars).

Per class, the anchors of that class are compared with the ground-truth boxes of that class
by the axis-aligned IoU of their nearest-BEV boxes (:func:`~cod_core.geometry.rotated_iou.boxes_nearest_bev_iou`):

- an anchor whose best IoU reaches ``matched_threshold`` is positive for its best box;
- every box's best anchor(s) are positive for it too (ties included), unless the box overlaps
  no anchor at all;
- an anchor whose best IoU is below ``unmatched_threshold`` and that is not positive is
  negative (background); the rest are ignored.

Ground-truth boxes with a negative label (ignored objects) and boxes with a class outside the
anchor classes are left out, as OpenPCDet does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from cod_core.geometry.rotated_iou import boxes_nearest_bev_iou
from cod_detectors.ops.anchors import AnchorConfig
from cod_detectors.ops.box_coders import ResidualCoder

__all__ = ["AnchorTargets", "AxisAlignedTargetAssigner"]


@dataclass(kw_only=True, eq=False)
class AnchorTargets:
    """Targets of a batch for ``N`` flattened anchors.

    Attributes:
        labels: (B, N) int64: ``c + 1`` positive for class ``c``, 0 background, -1 ignored.
        box_residuals: (B, N, 7) encoded targets (zeros where not positive).
        reg_weights: (B, N) float, 1 on positive anchors.
    """

    labels: torch.Tensor
    box_residuals: torch.Tensor
    reg_weights: torch.Tensor


class AxisAlignedTargetAssigner:
    """Assign flattened anchors ``(N, 7)`` with type classes ``anchor_class (N,)`` to boxes."""

    def __init__(
        self,
        *,
        configs: Sequence[AnchorConfig],
        box_coder: ResidualCoder | None = None,
    ) -> None:
        self.configs = tuple(configs)
        self.box_coder = box_coder or ResidualCoder()

    def assign_one(
        self,
        anchors: torch.Tensor,
        anchor_class: torch.Tensor,
        gt_boxes: torch.Tensor,
        gt_labels: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One sample: anchors (N, 7), anchor_class (N,), gt_boxes (M, 7), gt_labels (M,).

        Returns ``labels (N,)``, ``box_residuals (N, 7)``, ``reg_weights (N,)`` (see
        :class:`AnchorTargets`).
        """
        n = anchors.shape[0]
        labels = anchors.new_full((n,), -1, dtype=torch.int64)
        residuals = anchors.new_zeros((n, 7))
        gt_boxes = gt_boxes[:, :7].to(anchors.dtype)
        for cls, cfg in enumerate(self.configs):
            a_idx = (anchor_class == cls).nonzero().squeeze(1)
            g_idx = (gt_labels == cls).nonzero().squeeze(1)
            if a_idx.numel() == 0:
                continue
            if g_idx.numel() == 0:
                labels[a_idx] = 0
                continue
            cls_anchors, cls_gt = anchors[a_idx], gt_boxes[g_idx]
            iou = boxes_nearest_bev_iou(cls_anchors, cls_gt)  # (Na, Mg)
            best_iou, best_gt = iou.max(dim=1)
            cls_labels = torch.full_like(a_idx, -1)
            gt_of = torch.full_like(a_idx, -1)
            gt_best = iou.max(dim=0).values
            gt_best = torch.where(gt_best > 0, gt_best, torch.full_like(gt_best, -1.0))
            forced = (iou == gt_best[None, :]).any(dim=1)
            pos = best_iou >= cfg.matched_threshold
            cls_labels[forced | pos] = cls + 1
            gt_of[forced | pos] = best_gt[forced | pos]
            bg = (best_iou < cfg.unmatched_threshold) & ~forced
            # OpenPCDet: an anchor over matched_threshold is never below unmatched_threshold
            cls_labels[bg] = 0
            labels[a_idx] = cls_labels
            fg = cls_labels > 0
            residuals[a_idx[fg]] = self.box_coder.encode(cls_gt[gt_of[fg]], cls_anchors[fg])
        reg_weights = (labels > 0).to(anchors.dtype)
        return labels, residuals, reg_weights

    def assign(
        self,
        anchors: torch.Tensor,
        anchor_class: torch.Tensor,
        gt_boxes: Sequence[torch.Tensor],
        gt_labels: Sequence[torch.Tensor],
    ) -> AnchorTargets:
        """A batch: ``gt_boxes[b] (M_b, 7)`` and ``gt_labels[b] (M_b,)`` (label -1 = ignore)."""
        out = [
            self.assign_one(
                anchors, anchor_class, boxes.to(anchors.device), labels.to(anchors.device)
            )
            for boxes, labels in zip(gt_boxes, gt_labels)
        ]
        return AnchorTargets(
            labels=torch.stack([o[0] for o in out]),
            box_residuals=torch.stack([o[1] for o in out]),
            reg_weights=torch.stack([o[2] for o in out]),
        )
