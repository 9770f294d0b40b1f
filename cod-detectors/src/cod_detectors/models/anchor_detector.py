"""The shared frame of the anchor-based detectors (PointPillars, SECOND): voxelize, BEV, head.

A subclass builds its voxel encoder and backbones and implements :meth:`bev_features`; this
class does the rest of the Detector3D contract (cod_core.detector):

- ``batch.points``: B tensors (N_i, 4) in the LiDAR frame, voxelized per sample with
  ``max_voxels_train`` in training mode and ``max_voxels_test`` in eval mode.
- Losses are computed whenever ``batch.targets`` is given, in training and in eval mode (an
  eval-mode loss is a validation loss; no parameter is updated by computing it). Objects with
  label -1 are not training targets.
- Detections always: decoded, after NMS, detached, LiDAR frame.
"""

from __future__ import annotations

import abc
import copy
import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.mixed_precision import float32_region, float32_tensors
from cod_core.structures import Batch, Detections3D
from cod_detectors.models.anchor_head import AnchorHeadSingle, anchor_configs_for
from cod_detectors.ops.voxelize import batch_hard_voxelize, grid_size

__all__ = ["AnchorDetector3D", "anchor_detector_output", "build_anchor_head"]


def _require(config: Mapping[str, Any], key: str, model: str) -> Any:
    if key not in config:
        raise ValueError(f"{model} config lacks {key!r}; it has {sorted(config)}")
    return config[key]


def build_anchor_head(
    head_config: Mapping[str, Any],
    *,
    input_channels: int,
    class_names: Sequence[str],
    point_cloud_range: Sequence[float],
    grid_size: Sequence[int],
    model: str,
) -> AnchorHeadSingle:
    """An :class:`AnchorHeadSingle` from a preset's ``head`` table (``feature_map_stride``,
    ``anchors`` per class and the head's options) on the BEV grid ``grid_size`` ``(gx, gy, ...)``
    cells, its map ``ceil(gy / stride) x ceil(gx / stride)``."""
    head_cfg = dict(head_config)
    stride = int(_require(head_cfg, "feature_map_stride", model))
    head_cfg.pop("feature_map_stride")
    anchors = _require(head_cfg, "anchors", model)
    head_cfg.pop("anchors")
    gx, gy = int(grid_size[0]), int(grid_size[1])
    return AnchorHeadSingle(
        input_channels=input_channels,
        class_names=class_names,
        anchor_configs=anchor_configs_for(class_names, anchors),
        point_cloud_range=point_cloud_range,
        feature_map_size=(math.ceil(gy / stride), math.ceil(gx / stride)),
        **head_cfg,
    )


def anchor_detector_output(
    head: AnchorHeadSingle,
    bev: torch.Tensor,
    targets: Sequence[Any] | None,
    has_points: Sequence[bool] | None = None,
    *,
    decode: bool = True,
) -> Detector3DOutput:
    """Run ``head`` on BEV features ``(B, C, H, W)``: losses when ``targets`` are given (train
    and eval mode), detections when ``decode`` (empty ones otherwise); a sample with
    ``has_points[i]`` False gets none."""
    preds = float32_tensors(head(bev))  # (B, N, classes), (B, N, 7), (B, N, bins)
    device = bev.device
    with float32_region():  # losses and box decoding in float32 under autocast
        losses: dict[str, torch.Tensor] = {}
        if targets is not None:
            losses = head.loss(
                preds,
                [torch.as_tensor(t.boxes3d).to(device) for t in targets],
                [torch.as_tensor(t.labels).to(device) for t in targets],
            )
        if not decode:
            empty = [Detections3D.empty(device=device) for _ in range(len(bev))]
            return Detector3DOutput(losses=losses, detections=empty)
        detections = head.predict(preds)
    if has_points is not None:
        detections = [
            det if present else Detections3D.empty(device=device)
            for det, present in zip(detections, has_points)
        ]
    return Detector3DOutput(losses=losses, detections=detections)


class AnchorDetector3D(nn.Module, abc.ABC):
    """Base of the anchor-based detectors; ``config`` is a merged preset (see the TOML files)."""

    model_name = "anchor-detector"

    def __init__(self, *, config: Mapping[str, Any], class_names: Sequence[str]) -> None:
        super().__init__()
        if not class_names:
            raise ValueError(f"{self.model_name}: class_names must not be empty")
        self.class_names = tuple(class_names)
        self.config = copy.deepcopy(dict(config))
        name = self.model_name
        self.point_cloud_range = [float(v) for v in _require(config, "point_cloud_range", name)]
        self.voxel_size = [float(v) for v in _require(config, "voxel_size", name)]
        self.grid_size = grid_size(self.voxel_size, self.point_cloud_range)  # [gx, gy, gz]
        self.max_points_per_voxel = int(_require(config, "max_points_per_voxel", name))
        self.max_voxels = {
            True: int(_require(config, "max_voxels_train", name)),
            False: int(_require(config, "max_voxels_test", name)),
        }
        self.num_point_features = int(config.get("num_point_features", 4))

    def build_head(self, input_channels: int) -> AnchorHeadSingle:
        """The anchor head from the ``head`` table, on the BEV grid at ``feature_map_stride``."""
        return build_anchor_head(
            _require(self.config, "head", self.model_name),
            input_channels=input_channels,
            class_names=self.class_names,
            point_cloud_range=self.point_cloud_range,
            grid_size=self.grid_size,
            model=self.model_name,
        )

    @abc.abstractmethod
    def bev_features(
        self, voxels: torch.Tensor, coords: torch.Tensor, num_points: torch.Tensor, batch_size: int
    ) -> torch.Tensor:
        """Voxels (V, P, C), coords (V, 4) ``[b, z, y, x]``, num_points (V,) → BEV (B, C', ny, nx)."""

    def forward(self, batch: Batch) -> Detector3DOutput:
        points = [p[:, : self.num_point_features] for p in batch.points]
        if any(p.shape[1] != self.num_point_features for p in points):
            shapes = [tuple(p.shape) for p in batch.points]
            raise ValueError(
                f"{self.model_name}: points must have {self.num_point_features} columns, got {shapes}"
            )
        device = next(self.parameters()).device
        points = [p.to(device=device, dtype=torch.float32) for p in points]
        voxels, coords, num_points = batch_hard_voxelize(
            points,
            self.voxel_size,
            self.point_cloud_range,
            self.max_points_per_voxel,
            self.max_voxels[self.training],
        )
        bev = self.bev_features(voxels, coords, num_points, len(points))
        targets = batch.complete_targets(self.model_name)  # raises when only some are labelled
        decode = batch.needs_detections or not self.training
        return anchor_detector_output(self.head, bev, targets, decode=decode)
