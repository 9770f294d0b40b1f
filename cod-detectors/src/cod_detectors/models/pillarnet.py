"""PillarNet: dynamic pillars, a sparse 2D backbone, a two-scale BEV neck, an anchor or centre head.

points → :class:`DynamicPillarEncoder` (every point, pillars of ``voxel_size[:2]``) →
:class:`PillarSparseBackbone2d` (stride-8 sparse map + stride-16 dense map) →
:class:`PillarNetNeck` → at stride 8 either :class:`AnchorHeadSingle` (``dense_head =
"anchor"``: the ``kitti`` preset, OpenPCDet's ``kitti_models/pillarnet.yaml``) or
:class:`CenterHead` (``dense_head = "center"``: the ``tiny`` preset). LiDAR frame throughout;
BEV rows run along y and columns along x from ``point_cloud_range``'s minimum corner.

Losses are computed whenever the batch carries targets (train and eval mode); detections are
always produced (decoded, after the head's peak extraction / NMS, detached).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial
from typing import Any

import torch
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.plugins.specs import DetectorSpec
from cod_core.presets import record_preset
from cod_core.structures.batch import Batch
from cod_detectors.models.anchor_detector import anchor_detector_output, build_anchor_head
from cod_detectors.models.anchor_head import AnchorHeadSingle
from cod_detectors.models.center_detector import CenterDetector3D
from cod_detectors.models.center_head import (
    CenterDecodeConfig,
    CenterHead,
    center_detector_output,
    set_batch_norm_momentum,
)
from cod_detectors.models.dynamic_pillar_encoder import DynamicPillarEncoder
from cod_detectors.models.preset_config import ANCHOR_TABLES, preset_config
from cod_detectors.models.sparse_backbone2d import PillarSparseBackbone2d, dense_conv_block
from cod_detectors.ops.center_coder import CenterBoxCoder
from cod_detectors.presets import load_presets

NAME = "pillarnet"
_BatchNorm = partial(nn.BatchNorm2d, eps=1e-3, momentum=0.01)


class PillarNetNeck(nn.Module):
    """PillarNet's neck (OpenPCDet ``BaseBEVBackboneV1``): fuse the stride-8 and stride-16 maps.

    ``lateral``: 1×1 transposed conv of ``x_conv4`` to ``upsample_filters[0]``; ``top``: a 3×3
    conv of ``x_conv5`` to ``num_filters[1]`` and ``layer_nums[1]`` 3×3 convs, then a 2×2
    stride-2 transposed conv to ``upsample_filters[1]``; ``fuse``: a 3×3 conv of the
    concatenation to ``num_filters[0]`` and ``layer_nums[0]`` 3×3 convs. Every conv is bias-free
    with BN (eps 1e-3, momentum 0.01) + ReLU. Output ``(B, num_filters[0], H8, W8)``.
    """

    def __init__(
        self,
        *,
        in_channels: Sequence[int],
        layer_nums: Sequence[int] = (5, 5),
        num_filters: Sequence[int] = (256, 256),
        upsample_filters: Sequence[int] = (128, 128),
    ) -> None:
        super().__init__()
        c4, c5 = (int(c) for c in in_channels)
        n0, n1 = (int(n) for n in layer_nums)
        f0, f1 = (int(f) for f in num_filters)
        u0, u1 = (int(u) for u in upsample_filters)
        self.lateral = nn.Sequential(
            nn.ConvTranspose2d(c4, u0, 1, stride=1, bias=False), _BatchNorm(u0), nn.ReLU()
        )
        self.top = nn.Sequential(
            dense_conv_block(c5, f1), *(dense_conv_block(f1, f1) for _ in range(n1))
        )
        self.top_up = nn.Sequential(
            nn.ConvTranspose2d(f1, u1, 2, stride=2, bias=False), _BatchNorm(u1), nn.ReLU()
        )
        self.fuse = nn.Sequential(
            dense_conv_block(u0 + u1, f0), *(dense_conv_block(f0, f0) for _ in range(n0))
        )
        self.out_channels = f0

    def forward(self, x_conv4: torch.Tensor, x_conv5: torch.Tensor) -> torch.Tensor:
        up = torch.cat([self.lateral(x_conv4), self.top_up(self.top(x_conv5))], dim=1)
        return self.fuse(up)


DENSE_HEADS = ("anchor", "center")


class PillarNet(CenterDetector3D):
    """PillarNet; every constructor option is a preset key (``presets/pillarnet.toml``).

    It keeps the centre detectors' input checks and their contract that a sample without any
    point in range gets no detections, with either head.

    Args:
        class_names: names of the heatmap channels.
        point_cloud_range: ``(x_min, y_min, z_min, x_max, y_max, z_max)`` metres.
        voxel_size: pillar ``(vx, vy)``; a third value ``vz`` puts the z reference of the
            points' centre offsets at ``z_min + vz / 2`` (OpenPCDet's), by default the middle
            of the z range.
        encoder: :class:`DynamicPillarEncoder` options (``num_filters``, ``use_absolute_xyz``,
            ``use_cluster_xyz``, ``with_distance``).
        backbone_channels: ``(c1, c2, c3, c4)`` of the sparse backbone; ``dense_channels`` c5.
        neck_layer_nums / neck_num_filters / neck_upsample_filters: :class:`PillarNetNeck`.
        dense_head: ``"anchor"`` or ``"center"``.
        head: for ``"anchor"``, the anchor head table (``feature_map_stride`` 8, ``anchors``
            per class, :class:`AnchorHeadSingle` options); for ``"center"``, the
            :class:`CenterHead` options. The head runs at stride 8.
        decode: :class:`CenterDecodeConfig` options (centre head only).
        bn_momentum: if given, the running-statistics momentum of every BatchNorm layer
            (the published plan keeps its own: 0.01 in the backbones, 0.1 in the head).
    """

    model_name = "PillarNet"

    feature_map_stride = 8

    def __init__(
        self,
        *,
        class_names: Sequence[str],
        point_cloud_range: Sequence[float],
        voxel_size: Sequence[float],
        encoder: Mapping[str, Any],
        backbone_channels: Sequence[int],
        dense_channels: int,
        neck_layer_nums: Sequence[int],
        neck_num_filters: Sequence[int],
        neck_upsample_filters: Sequence[int],
        head: Mapping[str, Any],
        decode: Mapping[str, Any] | None = None,
        dense_head: str = "center",
        bn_momentum: float | None = None,
    ) -> None:
        super().__init__()
        if dense_head not in DENSE_HEADS:
            raise ValueError(
                f"PillarNet: dense_head must be one of {DENSE_HEADS}, got {dense_head!r}"
            )
        if (decode is None) != (dense_head == "anchor"):
            raise ValueError(
                "PillarNet: a decode table goes with the centre head only"
                f" (dense_head {dense_head!r}, decode {'given' if decode else 'missing'})"
            )
        self.dense_head = dense_head
        self.class_names = tuple(class_names)
        if not self.class_names:
            raise ValueError("PillarNet: class_names must not be empty")
        self.point_cloud_range = [float(v) for v in point_cloud_range]
        self.encoder = DynamicPillarEncoder(
            voxel_size=voxel_size, point_cloud_range=self.point_cloud_range, **encoder
        )
        self.backbone = PillarSparseBackbone2d(
            in_channels=self.encoder.out_channels,
            grid_size=self.encoder.grid_size,
            channels=backbone_channels,
            dense_channels=dense_channels,
        )
        self.neck = PillarNetNeck(
            in_channels=self.backbone.out_channels,
            layer_nums=neck_layer_nums,
            num_filters=neck_num_filters,
            upsample_filters=neck_upsample_filters,
        )
        self.head: CenterHead | AnchorHeadSingle
        if dense_head == "anchor":
            stride = int(head.get("feature_map_stride", self.feature_map_stride))
            if stride != self.feature_map_stride:
                raise ValueError(
                    f"PillarNet: the neck's map is at stride {self.feature_map_stride}; the anchor"
                    f" head's feature_map_stride is {stride}"
                )
            self.head = build_anchor_head(
                head,
                input_channels=self.neck.out_channels,
                class_names=self.class_names,
                point_cloud_range=self.point_cloud_range,
                grid_size=self.encoder.grid_size,
                model=self.model_name,
            )
        else:
            coder = CenterBoxCoder(
                point_cloud_range=self.point_cloud_range,
                voxel_size=self.encoder.voxel_size,
                feature_map_stride=self.feature_map_stride,
            )
            self.head = CenterHead(
                in_channels=self.neck.out_channels,
                num_classes=len(self.class_names),
                coder=coder,
                decode=CenterDecodeConfig(**(decode or {})),
                **head,
            )
        set_batch_norm_momentum(self, bn_momentum)

    def forward(self, batch: Batch) -> Detector3DOutput:
        device = self.neck.fuse[0][0].weight.device
        points = [self._check_points(p, i).to(device) for i, p in enumerate(batch.points)]
        features, occupied = self.bev_features(points)
        targets = batch.complete_targets(self.model_name)  # raises when only some are labelled
        decode = batch.needs_detections or not self.training
        if self.dense_head == "anchor":
            return anchor_detector_output(self.head, features, targets, occupied, decode=decode)
        return center_detector_output(self.head, features, targets, occupied, decode=decode)

    def bev_features(self, points: Sequence[torch.Tensor]) -> tuple[torch.Tensor, list[bool]]:
        """B clouds ``(N_i, 4)`` → BEV features ``(B, C, H / 8, W / 8)`` and, per sample,
        whether any pillar was occupied."""
        features, coords = self.encoder(points)
        occupied = torch.bincount(coords[:, 0].long(), minlength=len(points)) > 0
        x_conv4, x_conv5 = self.backbone(features, coords, len(points))
        return self.neck(x_conv4, x_conv5), occupied.tolist()


def build(preset: str, class_names: Sequence[str], **overrides: Any) -> PillarNet:
    """PillarNet from the named preset of ``presets/pillarnet.toml`` and overrides."""
    config = preset_config(NAME, preset, overrides, open_tables=ANCHOR_TABLES)
    try:
        model = PillarNet(class_names=class_names, **config)
    except TypeError as exc:
        raise ValueError(f"pillarnet preset {preset!r}: {exc}") from exc
    return record_preset(model, name=NAME, preset=preset, config=config)


def detector_spec() -> DetectorSpec:
    return DetectorSpec(
        name=NAME,
        description="PillarNet: dynamic pillars, sparse 2D backbone, two-scale BEV neck, anchor (kitti) or centre (tiny) head",
        presets=load_presets(NAME),
        build=build,
    )
