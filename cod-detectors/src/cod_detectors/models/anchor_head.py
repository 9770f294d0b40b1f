"""Single-scale anchor head of SECOND / PointPillars (OpenPCDet's ``AnchorHeadSingle``).

Input: the BEV map ``(B, C, ny, nx)`` (rows along LiDAR y, columns along x) covering
``point_cloud_range``. Three 1×1 convs give per anchor type (``A`` per location, see
:mod:`cod_detectors.ops.anchors`) class logits, box residuals (:class:`ResidualCoder`) and
direction-bin logits. Flattened predictions are ``(B, N, ·)`` with ``N = ny * nx * A`` in the
anchors' order.

Losses (normalized by each sample's number of positive anchors, summed over the batch, divided
by the batch size, as OpenPCDet): sigmoid focal loss on positives and negatives, smooth-L1 on
the sine-difference encoded residuals of positives, cross entropy of the direction bin of
positives. Detections: sigmoid scores, best class, score threshold, class-agnostic (or per
class) rotated NMS, boxes decoded in the LiDAR frame with the heading put in the predicted
direction bin.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from cod_core.geometry.nms import multiclass_nms, rotated_nms
from cod_core.structures import Detections3D
from cod_detectors.ops.anchors import AnchorConfig, generate_anchors
from cod_detectors.ops.box_coders import ResidualCoder, apply_direction, direction_targets
from cod_detectors.ops.losses import (
    add_sin_difference,
    sigmoid_focal_loss,
    weighted_cross_entropy_loss,
    weighted_smooth_l1_loss,
)
from cod_detectors.ops.target_assigner import AxisAlignedTargetAssigner

__all__ = ["AnchorHeadSingle", "anchor_configs_for"]


def anchor_configs_for(
    class_names: Sequence[str], anchors: Mapping[str, Mapping[str, Any]]
) -> list[AnchorConfig]:
    """The anchor config of each class in ``class_names`` from a preset's ``anchors`` table."""
    missing = [c for c in class_names if c not in anchors]
    if missing:
        raise ValueError(
            f"no anchors for classes {missing} in the preset; it has {sorted(anchors)}"
        )
    return [AnchorConfig.from_dict(name, anchors[name]) for name in class_names]


class AnchorHeadSingle(nn.Module):
    """Anchor head with losses and post-processing (see the module docstring)."""

    def __init__(
        self,
        *,
        input_channels: int,
        class_names: Sequence[str],
        anchor_configs: Sequence[AnchorConfig],
        point_cloud_range: Sequence[float],
        feature_map_size: tuple[int, int],
        use_direction_classifier: bool = True,
        dir_offset: float = 0.78539,
        dir_limit_offset: float = 0.0,
        num_dir_bins: int = 2,
        cls_weight: float = 1.0,
        loc_weight: float = 2.0,
        dir_weight: float = 0.2,
        code_weights: Sequence[float] = (1.0,) * 7,
        focal_alpha: float = 0.25,
        focal_gamma: float = 2.0,
        smooth_l1_beta: float = 1.0 / 9.0,
        score_thresh: float = 0.1,
        nms_thresh: float = 0.01,
        nms_pre_max_size: int = 4096,
        nms_post_max_size: int = 500,
        multi_class_nms: bool = False,
    ) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        self.num_classes = len(self.class_names)
        self.anchor_configs = tuple(anchor_configs)
        anchors, anchor_class = generate_anchors(
            self.anchor_configs,
            point_cloud_range=point_cloud_range,
            feature_map_size=feature_map_size,
        )
        self.feature_map_size = tuple(int(v) for v in feature_map_size)
        self.num_anchors_per_location = int(anchors.shape[2])
        self.register_buffer("anchors", anchors.reshape(-1, 7), persistent=False)
        self.register_buffer(
            "anchor_class",
            anchor_class.repeat(anchors.shape[0] * anchors.shape[1]),
            persistent=False,
        )
        a = self.num_anchors_per_location
        self.conv_cls = nn.Conv2d(input_channels, a * self.num_classes, 1)
        self.conv_box = nn.Conv2d(input_channels, a * 7, 1)
        self.use_direction_classifier = use_direction_classifier
        self.num_dir_bins = int(num_dir_bins)
        self.conv_dir_cls = (
            nn.Conv2d(input_channels, a * self.num_dir_bins, 1)
            if use_direction_classifier
            else None
        )
        self.dir_offset, self.dir_limit_offset = float(dir_offset), float(dir_limit_offset)
        self.box_coder = ResidualCoder()
        self.assigner = AxisAlignedTargetAssigner(
            configs=self.anchor_configs, box_coder=self.box_coder
        )
        self.loss_weights = {
            "cls": float(cls_weight),
            "loc": float(loc_weight),
            "dir": float(dir_weight),
        }
        self.code_weights = tuple(float(w) for w in code_weights)
        self.focal_alpha, self.focal_gamma = float(focal_alpha), float(focal_gamma)
        self.smooth_l1_beta = float(smooth_l1_beta)
        self.score_thresh, self.nms_thresh = float(score_thresh), float(nms_thresh)
        self.nms_pre_max_size, self.nms_post_max_size = (
            int(nms_pre_max_size),
            int(nms_post_max_size),
        )
        self.multi_class_nms = bool(multi_class_nms)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Class bias at prior 0.01 (focal loss), box weights N(0, 0.001²), box bias 0."""
        prior = 0.01
        nn.init.constant_(self.conv_cls.bias, -math.log((1 - prior) / prior))
        nn.init.normal_(self.conv_box.weight, mean=0.0, std=0.001)
        nn.init.zeros_(self.conv_box.bias)

    def forward(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """BEV map (B, C, ny, nx) → ``cls`` (B, N, classes), ``box`` (B, N, 7), ``dir`` (B, N, bins)."""
        b, _, h, w = features.shape
        if (h, w) != self.feature_map_size:
            raise ValueError(
                f"AnchorHeadSingle: feature map {(h, w)} differs from the anchor grid"
                f" {self.feature_map_size}"
            )

        def flat(x: torch.Tensor, k: int) -> torch.Tensor:
            return x.permute(0, 2, 3, 1).reshape(b, -1, k)

        preds = {
            "cls": flat(self.conv_cls(features), self.num_classes),
            "box": flat(self.conv_box(features), 7),
        }
        if self.conv_dir_cls is not None:
            preds["dir"] = flat(self.conv_dir_cls(features), self.num_dir_bins)
        return preds

    def loss(
        self,
        preds: Mapping[str, torch.Tensor],
        gt_boxes: Sequence[torch.Tensor],
        gt_labels: Sequence[torch.Tensor],
    ) -> dict[str, torch.Tensor]:
        """``loss_cls``, ``loss_box`` and ``loss_dir`` for boxes (M_b, 7), labels (M_b,) (-1 ignore)."""
        targets = self.assigner.assign(self.anchors, self.anchor_class, gt_boxes, gt_labels)
        cls_preds, box_preds = preds["cls"], preds["box"]
        b = cls_preds.shape[0]
        labels = targets.labels
        positives = (labels > 0).to(cls_preds.dtype)
        negatives = (labels == 0).to(cls_preds.dtype)
        normalizer = positives.sum(dim=1, keepdim=True).clamp(min=1.0)
        cls_weights = (positives + negatives) / normalizer
        reg_weights = positives / normalizer
        one_hot = torch.zeros_like(cls_preds)
        pos_idx = (labels > 0).nonzero()
        one_hot[pos_idx[:, 0], pos_idx[:, 1], labels[labels > 0] - 1] = 1.0
        cls_loss = (
            sigmoid_focal_loss(
                cls_preds, one_hot, cls_weights, alpha=self.focal_alpha, gamma=self.focal_gamma
            ).sum()
            / b
        )
        pred_enc, target_enc = add_sin_difference(box_preds, targets.box_residuals)
        box_loss = (
            weighted_smooth_l1_loss(
                pred_enc,
                target_enc,
                reg_weights,
                beta=self.smooth_l1_beta,
                code_weights=self.code_weights,
            ).sum()
            / b
        )
        losses = {
            "loss_cls": cls_loss * self.loss_weights["cls"],
            "loss_box": box_loss * self.loss_weights["loc"],
        }
        if "dir" in preds:
            dir_t = direction_targets(
                self.anchors.expand(b, -1, -1),
                targets.box_residuals,
                dir_offset=self.dir_offset,
                num_bins=self.num_dir_bins,
            )
            dir_loss = weighted_cross_entropy_loss(preds["dir"], dir_t, reg_weights).sum() / b
            losses["loss_dir"] = dir_loss * self.loss_weights["dir"]
        return losses

    @torch.no_grad()
    def decode_boxes(self, preds: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """(B, N, 7) LiDAR boxes, headings in the predicted direction bin."""
        boxes = self.box_coder.decode(
            preds["box"], self.anchors.expand(preds["box"].shape[0], -1, -1)
        )
        if "dir" in preds:
            yaw = apply_direction(
                boxes[..., 6],
                preds["dir"].argmax(dim=-1),
                dir_offset=self.dir_offset,
                dir_limit_offset=self.dir_limit_offset,
                num_bins=self.num_dir_bins,
            )
            boxes = torch.cat([boxes[..., :6], yaw[..., None]], dim=-1)
        return boxes

    @torch.no_grad()
    def predict(self, preds: Mapping[str, torch.Tensor]) -> list[Detections3D]:
        """Per sample: score threshold, NMS, at most ``nms_post_max_size`` detections."""
        boxes_all = self.decode_boxes(preds)
        probs = torch.sigmoid(preds["cls"].detach())
        out = []
        for boxes, prob in zip(boxes_all, probs):
            scores, labels = prob.max(dim=-1)
            keep = (scores > self.score_thresh).nonzero().squeeze(1)
            boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
            if self.multi_class_nms:
                sel = multiclass_nms(
                    boxes,
                    scores,
                    labels,
                    self.nms_thresh,
                    self.nms_pre_max_size,
                    self.nms_post_max_size,
                )
            else:
                sel = rotated_nms(
                    boxes, scores, self.nms_thresh, self.nms_pre_max_size, self.nms_post_max_size
                )
            out.append(
                Detections3D(
                    boxes=boxes[sel].float().contiguous(),
                    scores=scores[sel].float().contiguous(),
                    labels=labels[sel].long().contiguous(),
                )
            )
        return out
