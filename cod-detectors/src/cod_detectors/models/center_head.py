"""CenterPoint's centre head: per-class heatmap plus per-cell box regression on a BEV map.

Input: ``(B, C_in, H, W)`` BEV features (row = LiDAR y, column = LiDAR x, the geometry of
the head's :class:`~cod_detectors.ops.center_coder.CenterBoxCoder`). A shared 3×3 conv + BN +
ReLU feeds one branch per output, each ``num_conv - 1`` × (3×3 conv + BN + ReLU) and a final
3×3 conv:

- ``heatmap`` (num_classes): logits of the centre heatmaps (final bias −2.19, i.e. p ≈ 0.1);
- ``offset`` (2): sub-cell centre offset; ``z`` (1): centre height (metres);
  ``log_size`` (3): ``log(dx, dy, dz)``; ``rot`` (2): ``(cos yaw, sin yaw)``.

Losses (CenterPoint): CenterNet's penalty-reduced focal loss on the heatmap times
``cls_weight``; L1 between the 8 regression channels at the object centres and their codes,
per channel normalised by the number of objects, weighted by ``code_weights``, times
``loc_weight`` (2.0).

Decoding: sigmoid heatmap; optional 3×3 max-pool peak extraction (a cell survives only if it is
the maximum of its neighbourhood); the top ``max_detections`` cells over all classes; the score
threshold and the centre range; optional class-agnostic rotated NMS. Either peak extraction,
NMS, or both (OpenPCDet's KITTI setting) can be chosen.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.geometry.nms import rotated_nms
from cod_core.mixed_precision import float32_region, float32_tensors
from cod_core.structures.annotations import Annotations
from cod_core.structures.detections import Detections3D
from cod_detectors.ops.center_coder import CODE_SIZE, CenterBoxCoder
from cod_detectors.ops.heatmap import CenterTargets, assign_center_targets
from cod_detectors.ops.losses import gaussian_focal_loss

#: Regression branches and their channels, in code order (see ``center_coder.CODE_NAMES``).
REGRESSION_HEADS: tuple[tuple[str, int], ...] = (
    ("offset", 2),
    ("z", 1),
    ("log_size", 3),
    ("rot", 2),
)
HEATMAP_INIT_BIAS = -2.19
_LOG_SIZE_LIMIT = 10.0


@dataclass(frozen=True, kw_only=True)
class CenterDecodeConfig:
    """How heatmaps become boxes.

    Attributes:
        score_threshold: minimum sigmoid score kept.
        max_detections: top-K cells taken per sample (over all classes).
        peak_extraction: ``"maxpool"`` (3×3 max-pool peaks) or ``"none"``.
        nms_iou_threshold: BEV IoU of class-agnostic rotated NMS, or None for no NMS.
        nms_pre_max_size: boxes entering NMS (highest scores first).
        nms_post_max_size: boxes kept after NMS.
        post_center_range: ``(x_min, y_min, z_min, x_max, y_max, z_max)`` that decoded centres
            must lie in, or None.
    """

    score_threshold: float = 0.1
    max_detections: int = 500
    peak_extraction: str = "maxpool"
    nms_iou_threshold: float | None = 0.01
    nms_pre_max_size: int = 4096
    nms_post_max_size: int = 500
    post_center_range: Sequence[float] | None = None

    def __post_init__(self) -> None:
        if self.peak_extraction not in ("maxpool", "none"):
            raise ValueError(
                f"CenterDecodeConfig: peak_extraction must be 'maxpool' or 'none', got"
                f" {self.peak_extraction!r}"
            )
        if self.peak_extraction == "none" and self.nms_iou_threshold is None:
            raise ValueError(
                "CenterDecodeConfig: with peak_extraction 'none' an nms_iou_threshold is needed"
            )
        if self.post_center_range is not None and len(self.post_center_range) != 6:
            raise ValueError(
                f"CenterDecodeConfig: post_center_range must have 6 numbers, got"
                f" {list(self.post_center_range)}"
            )


def _branch(channels: int, out_channels: int, num_conv: int, *, heatmap: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for _ in range(num_conv - 1):
        layers += [
            nn.Conv2d(channels, channels, 3, padding=1, bias=True),
            nn.BatchNorm2d(channels),
            nn.ReLU(),
        ]
    layers.append(nn.Conv2d(channels, out_channels, 3, padding=1, bias=True))
    branch = nn.Sequential(*layers)
    if heatmap:
        nn.init.constant_(branch[-1].bias, HEATMAP_INIT_BIAS)
    else:
        for module in branch.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight)
                nn.init.zeros_(module.bias)
    return branch


class CenterHead(nn.Module):
    """Centre heatmap + box regression head (single task, all classes in one heatmap)."""

    def __init__(
        self,
        *,
        in_channels: int,
        num_classes: int,
        coder: CenterBoxCoder,
        shared_channels: int = 64,
        num_conv: int = 2,
        cls_weight: float = 1.0,
        loc_weight: float = 2.0,
        code_weights: Sequence[float] = (1.0,) * CODE_SIZE,
        gaussian_overlap: float = 0.1,
        min_radius: int = 2,
        max_objects: int = 500,
        decode: CenterDecodeConfig | None = None,
    ) -> None:
        super().__init__()
        if len(code_weights) != CODE_SIZE:
            raise ValueError(
                f"CenterHead: code_weights needs {CODE_SIZE} values, got {code_weights}"
            )
        if num_classes < 1 or num_conv < 1:
            raise ValueError(
                f"CenterHead: num_classes ({num_classes}) and num_conv ({num_conv}) must be >= 1"
            )
        self.num_classes = int(num_classes)
        self.coder = coder
        self.cls_weight = float(cls_weight)
        self.loc_weight = float(loc_weight)
        self.register_buffer(
            "code_weights", torch.tensor([float(w) for w in code_weights]), persistent=False
        )
        self.gaussian_overlap = float(gaussian_overlap)
        self.min_radius = int(min_radius)
        self.max_objects = int(max_objects)
        self.decode_config = decode or CenterDecodeConfig()
        self.shared_conv = nn.Sequential(
            nn.Conv2d(in_channels, shared_channels, 3, padding=1, bias=True),
            nn.BatchNorm2d(shared_channels),
            nn.ReLU(),
        )
        self.heatmap = _branch(shared_channels, self.num_classes, num_conv, heatmap=True)
        self.regression = nn.ModuleDict(
            {
                name: _branch(shared_channels, channels, num_conv, heatmap=False)
                for name, channels in REGRESSION_HEADS
            }
        )

    def forward(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """``(B, C_in, H, W)`` → ``{"heatmap": (B, num_classes, H, W), "code": (B, 8, H, W)}``."""
        h, w = self.coder.feature_map_size
        if features.dim() != 4 or tuple(features.shape[2:]) != (h, w):
            raise ValueError(
                f"CenterHead: expected (B, C, {h}, {w}) features for its coder's map, got"
                f" {tuple(features.shape)}"
            )
        x = self.shared_conv(features)
        code = torch.cat([self.regression[name](x) for name, _ in REGRESSION_HEADS], dim=1)
        return {"heatmap": self.heatmap(x), "code": code}

    def targets(
        self, boxes: Sequence[torch.Tensor], labels: Sequence[torch.Tensor]
    ) -> CenterTargets:
        """Heatmap and regression targets for per-sample LiDAR boxes and labels."""
        return assign_center_targets(
            boxes,
            labels,
            coder=self.coder,
            num_classes=self.num_classes,
            gaussian_overlap=self.gaussian_overlap,
            min_radius=self.min_radius,
            max_objects=self.max_objects,
        )

    def loss(
        self, preds: dict[str, torch.Tensor], targets: CenterTargets
    ) -> dict[str, torch.Tensor]:
        """``{"loss_heatmap", "loss_regression"}`` scalars (already weighted)."""
        heatmap = targets.heatmap.to(preds["heatmap"].device)
        loss_hm = gaussian_focal_loss(preds["heatmap"].sigmoid(), heatmap) * self.cls_weight
        code = preds["code"]
        b, c, h, w = code.shape
        flat = code.permute(0, 2, 3, 1).reshape(b, h * w, c)
        picked = flat[targets.batch_index, targets.cell_index]  # (N, 8)
        per_channel = (picked - targets.codes.to(picked.dtype)).abs().sum(dim=0)
        per_channel = per_channel / (targets.num_objects + 1e-4)
        loss_reg = (per_channel * self.code_weights.to(per_channel.dtype)).sum() * self.loc_weight
        return {"loss_heatmap": loss_hm, "loss_regression": loss_reg}

    @torch.no_grad()
    def decode(self, preds: dict[str, torch.Tensor]) -> list[Detections3D]:
        """Per-sample detections (LiDAR frame), see the module docstring."""
        cfg = self.decode_config
        heat = preds["heatmap"].detach().sigmoid()
        code = preds["code"].detach()
        b, c, h, w = heat.shape
        if cfg.peak_extraction == "maxpool":
            pooled = F.max_pool2d(heat, kernel_size=3, stride=1, padding=1)
            heat = heat * (pooled == heat).to(heat.dtype)
        k = min(int(cfg.max_detections), c * h * w)
        scores, index = heat.reshape(b, -1).topk(k, dim=1)
        labels = index // (h * w)
        cell = index % (h * w)
        cells = torch.stack([cell % w, cell // w], dim=-1)  # (B, K, 2) as (ix, iy)
        flat = code.permute(0, 2, 3, 1).reshape(b, h * w, CODE_SIZE)
        out = []
        for i in range(b):
            codes = flat[i, cell[i]].clone()
            codes[:, 3:6] = codes[:, 3:6].clamp(-_LOG_SIZE_LIMIT, _LOG_SIZE_LIMIT)
            boxes = self.coder.decode(cells[i], codes)
            keep = scores[i] > cfg.score_threshold
            if cfg.post_center_range is not None:
                lo = boxes.new_tensor(cfg.post_center_range[:3])
                hi = boxes.new_tensor(cfg.post_center_range[3:])
                keep &= ((boxes[:, :3] >= lo) & (boxes[:, :3] <= hi)).all(dim=1)
            keep &= torch.isfinite(boxes).all(dim=1)
            det_boxes, det_scores, det_labels = boxes[keep], scores[i][keep], labels[i][keep]
            if cfg.nms_iou_threshold is not None and det_boxes.shape[0] > 0:
                selected = rotated_nms(
                    det_boxes,
                    det_scores,
                    float(cfg.nms_iou_threshold),
                    pre_max_size=cfg.nms_pre_max_size,
                    post_max_size=cfg.nms_post_max_size,
                )
                det_boxes, det_scores, det_labels = (
                    det_boxes[selected],
                    det_scores[selected],
                    det_labels[selected],
                )
            out.append(
                Detections3D(
                    boxes=det_boxes.contiguous(),
                    scores=det_scores.contiguous(),
                    labels=det_labels.to(torch.int64).contiguous(),
                )
            )
        return out


def center_detector_output(
    head: CenterHead,
    features: torch.Tensor,
    targets: Sequence[Annotations] | None,
    has_points: Sequence[bool],
    *,
    decode: bool = True,
) -> Detector3DOutput:
    """Run ``head`` on BEV ``features``: losses when ``targets`` are given, detections when
    ``decode`` (empty ones otherwise).

    Losses are computed whenever the batch carries targets, in training and in eval mode (a
    validation loss); objects labelled -1 (ignore) are not targets. A sample without any point
    in the detector's range (``has_points[i]`` False) gets no detections. Under autocast the
    losses and the decoding run in float32 (:mod:`cod_core.mixed_precision`).
    """
    preds = float32_tensors(head(features))  # heatmap (B, classes, H, W), code (B, 8, H, W)
    device = features.device
    with float32_region():
        losses: dict[str, torch.Tensor] = {}
        if targets is not None:
            boxes = [
                torch.as_tensor(t.boxes3d, dtype=torch.float32, device=device) for t in targets
            ]
            labels = [torch.as_tensor(t.labels, dtype=torch.int64, device=device) for t in targets]
            losses = head.loss(preds, head.targets(boxes, labels))
        if not decode:
            empty = [Detections3D.empty(device=device) for _ in range(len(features))]
            return Detector3DOutput(losses=losses, detections=empty)
        decoded = head.decode(preds)
    detections = [
        det if present else Detections3D.empty(device=device)
        for det, present in zip(decoded, has_points)
    ]
    return Detector3DOutput(losses=losses, detections=detections)


def set_batch_norm_momentum(module: nn.Module, momentum: float | None) -> None:
    """Give every BatchNorm layer of ``module`` this running-statistics momentum (None: keep).

    The published plans use 0.01 in the backbones (tuned for 80-epoch schedules); a short CPU
    schedule needs a faster one, or the eval-mode statistics lag the weights.
    """
    if momentum is None:
        return
    for m in module.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.momentum = float(momentum)
