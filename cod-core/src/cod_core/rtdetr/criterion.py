"""RT-DETR training loss.

For every query group and decoder layer: the varifocal classification loss (VFL, Zhang et
al. 2021: BCE against ``IoU × one-hot`` for matched queries, weighted ``α p^γ`` for the
others; α 0.75, γ 2, weight 1), and for matched queries the L1 box loss (weight 5) and the
GIoU loss (weight 2), each summed and divided by the number of objects. Groups:

- the top-k queries at every decoder layer and the encoder top-k proposals, matched by the
  Hungarian matcher layer by layer;
- the denoising groups (positive query ``k`` of a group ↔ object ``k``; normalized by
  ``objects × groups``);
- the caller's extra queries at every layer: with a caller-given assignment (query ``i`` ↔
  object ``j``, normalized by the number of assigned pairs) or by the Hungarian matcher.

Returned keys (all already weighted; the training loss is their sum):
``loss_{vfl,bbox,giou}`` last layer, ``..._aux_{i}`` earlier layers, ``..._enc`` encoder,
``..._dn_{i}`` denoising, ``..._extra_{i}`` extra queries.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from cod_core.mixed_precision import float32_region

from .box_ops import box_cxcywh_to_xyxy, elementwise_box_iou, elementwise_generalized_box_iou
from .distributed import average_count
from .matcher import HungarianMatcher, MatchIndices
from .outputs import DenoisingMeta, RTDETROutput
from .targets import DetectionTarget, as_detection_targets

__all__ = ["RTDETRCriterion", "denoising_match_indices"]


def denoising_match_indices(meta: DenoisingMeta, targets: list[DetectionTarget]) -> MatchIndices:
    """Positive denoising query ↔ object index for every group (see :class:`DenoisingMeta`)."""
    out: MatchIndices = []
    for positive, target in zip(meta.positive_index, targets):
        objects = torch.arange(len(target), dtype=torch.int64, device=positive.device)
        out.append((positive, objects.repeat(meta.num_groups)))
    return out


class RTDETRCriterion:
    """``criterion(outputs, targets, extra_indices=None, match_extra=True, topk_targets=None)``
    ``-> dict[str, Tensor]``.

    ``targets`` as for the model (dicts or objects with ``boxes``/``labels``). For the
    extra queries, ``extra_indices`` (per image ``(query_index, target_index)`` int64) gives
    the assignment; without it they are Hungarian-matched when ``match_extra`` is True, and
    left out of the loss otherwise. Unassigned extra queries are trained towards background.
    ``topk_targets`` (same layout as ``targets``), when given, are what the top-k and encoder
    queries are matched against (COD: only the objects no extra query claimed), normalized by
    their own count; denoising and extra queries always use ``targets``. Object counts are
    averaged over ranks under torch.distributed.
    """

    def __init__(
        self,
        *,
        num_classes: int,
        matcher: HungarianMatcher | None = None,
        weight_vfl: float = 1.0,
        weight_bbox: float = 5.0,
        weight_giou: float = 2.0,
        alpha: float = 0.75,
        gamma: float = 2.0,
    ) -> None:
        self.num_classes = num_classes
        self.matcher = matcher if matcher is not None else HungarianMatcher()
        self.weight_vfl = weight_vfl
        self.weight_bbox = weight_bbox
        self.weight_giou = weight_giou
        self.alpha = alpha
        self.gamma = gamma

    def group_losses(
        self,
        logits: Tensor,
        boxes: Tensor,
        targets: list[DetectionTarget],
        indices: MatchIndices,
        num_boxes: float,
        valid: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Weighted ``{"vfl", "bbox", "giou"}`` of one layer of one group.

        ``logits (B, Q, C)``, ``boxes (B, Q, 4)``; ``valid (B, Q)`` drops padded queries.
        """
        batch_idx = torch.cat([torch.full_like(q, b) for b, (q, _) in enumerate(indices)])
        query_idx = torch.cat([q for q, _ in indices])
        matched_boxes = boxes[batch_idx, query_idx]
        target_boxes = torch.cat([t.boxes[j] for t, (_, j) in zip(targets, indices)])
        target_labels = torch.cat([t.labels[j] for t, (_, j) in zip(targets, indices)])
        pred_xyxy = box_cxcywh_to_xyxy(matched_boxes)
        target_xyxy = box_cxcywh_to_xyxy(target_boxes)

        iou, _ = elementwise_box_iou(pred_xyxy.detach(), target_xyxy)
        one_hot = torch.zeros_like(logits)
        one_hot[batch_idx, query_idx, target_labels] = 1.0
        score = torch.zeros_like(logits)
        score[batch_idx, query_idx, target_labels] = iou.to(logits.dtype)
        prob = logits.detach().sigmoid()
        weight = self.alpha * prob.pow(self.gamma) * (1.0 - one_hot) + score
        vfl = F.binary_cross_entropy_with_logits(logits, score, weight=weight, reduction="none")
        if valid is not None:
            vfl = vfl * valid[..., None].to(vfl.dtype)
        l1 = F.l1_loss(matched_boxes, target_boxes, reduction="sum")
        giou = (1.0 - elementwise_generalized_box_iou(pred_xyxy, target_xyxy)).sum()
        return {
            "vfl": self.weight_vfl * vfl.sum() / num_boxes,
            "bbox": self.weight_bbox * l1 / num_boxes,
            "giou": self.weight_giou * giou / num_boxes,
        }

    # matching and losses in float32 under autocast (RT-DETR runs its criterion outside
    # autocast); the outputs' logits and boxes are float32 already
    @float32_region()
    def __call__(
        self,
        outputs: RTDETROutput,
        targets: Sequence[Any],
        *,
        extra_indices: MatchIndices | None = None,
        match_extra: bool = True,
        topk_targets: Sequence[Any] | None = None,
    ) -> dict[str, Tensor]:
        device = outputs.logits.device
        batch_size = outputs.logits.shape[0]
        targets = as_detection_targets(
            targets, batch_size=batch_size, num_classes=self.num_classes, device=device
        )
        num_boxes = average_count(sum(len(t) for t in targets), device)
        if topk_targets is None:
            topk, num_topk = targets, num_boxes
        else:
            topk = as_detection_targets(
                topk_targets, batch_size=batch_size, num_classes=self.num_classes, device=device
            )
            num_topk = average_count(sum(len(t) for t in topk), device)
        losses: dict[str, Tensor] = {}

        def add(group: dict[str, Tensor], suffix: str) -> None:
            for name, value in group.items():
                losses[f"loss_{name}{suffix}"] = value

        layers = outputs.decoder.num_layers
        for i in range(layers):
            logits, boxes = outputs.decoder.layer(i)
            indices = self.matcher(logits, boxes, topk)
            suffix = "" if i == layers - 1 else f"_aux_{i}"
            add(self.group_losses(logits, boxes, topk, indices, num_topk), suffix)
        logits, boxes = outputs.encoder.layer(0)
        add(
            self.group_losses(logits, boxes, topk, self.matcher(logits, boxes, topk), num_topk),
            "_enc",
        )

        if outputs.denoising is not None and outputs.denoising_meta is not None:
            meta = outputs.denoising_meta
            indices = denoising_match_indices(meta, targets)
            for i in range(outputs.denoising.num_layers):
                logits, boxes = outputs.denoising.layer(i)
                group = self.group_losses(
                    logits, boxes, targets, indices, num_boxes * meta.num_groups
                )
                if not meta.has_objects:  # padded group of an object-free batch
                    group = {name: value * 0.0 for name, value in group.items()}
                add(group, f"_dn_{i}")

        extra = outputs.extra
        if extra is None and extra_indices is not None:
            raise ValueError("extra_indices given but the outputs carry no extra queries")
        if extra is not None and (extra_indices is not None or match_extra):
            if extra_indices is not None:
                self._check_indices(extra_indices, targets, extra.logits.shape[2], extra.valid)
                num_pairs = average_count(
                    sum(int(q.numel()) for q, _ in extra_indices), outputs.logits.device
                )
            for i in range(extra.num_layers):
                logits, boxes = extra.layer(i)
                if extra_indices is None:
                    indices = self.matcher(logits, boxes, targets, extra.valid)
                    norm = num_boxes
                else:
                    indices, norm = extra_indices, num_pairs
                add(
                    self.group_losses(logits, boxes, targets, indices, norm, extra.valid),
                    f"_extra_{i}",
                )
        return losses

    @staticmethod
    def _check_indices(
        indices: MatchIndices,
        targets: list[DetectionTarget],
        num_queries: int,
        valid: Tensor | None,
    ) -> None:
        if len(indices) != len(targets):
            raise ValueError(f"extra_indices has {len(indices)} entries for {len(targets)} images")
        for b, ((q, t), target) in enumerate(zip(indices, targets)):
            if q.shape != t.shape or q.ndim != 1:
                raise ValueError(
                    f"extra_indices[{b}]: query and target index must be equal-length 1D"
                )
            if q.numel() == 0:
                continue
            if int(q.min()) < 0 or int(q.max()) >= num_queries:
                raise ValueError(f"extra_indices[{b}]: query index out of [0, {num_queries})")
            if int(t.min()) < 0 or int(t.max()) >= len(target):
                raise ValueError(f"extra_indices[{b}]: target index out of [0, {len(target)})")
            if q.unique().numel() != q.numel() or t.unique().numel() != t.numel():
                raise ValueError(f"extra_indices[{b}]: an index is assigned twice")
            if valid is not None and not bool(valid[b, q].all()):
                raise ValueError(f"extra_indices[{b}]: a padded extra query is assigned")
