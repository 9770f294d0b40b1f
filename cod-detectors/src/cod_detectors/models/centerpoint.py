"""CenterPoint (voxel version, as OpenPCDet's KITTI ``centerpoint.yaml``).

points → hard voxelization → mean VFE → ``VoxelResBackBone8x`` → height compression → BEV
backbone → :class:`CenterHead`. All geometry is in the LiDAR frame; the BEV map's rows run
along y and columns along x from ``point_cloud_range``'s minimum corner.

Losses are computed whenever the batch carries targets (train and eval mode); detections are
always produced (decoded, after the head's peak extraction / NMS, detached).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from cod_core.plugins.specs import DetectorSpec
from cod_core.presets import record_preset
from cod_detectors.models.backbone3d_res import VoxelResBackBone8x
from cod_detectors.models.bev_backbone import BaseBEVBackbone
from cod_detectors.models.center_detector import CenterDetector3D
from cod_detectors.models.center_head import (
    CenterDecodeConfig,
    CenterHead,
    set_batch_norm_momentum,
)
from cod_detectors.models.height_compression import HeightCompression
from cod_detectors.models.preset_config import preset_config
from cod_detectors.models.vfe import MeanVFE
from cod_detectors.ops.center_coder import CenterBoxCoder
from cod_detectors.ops.voxelize import batch_hard_voxelize, grid_size
from cod_detectors.presets import load_presets

NAME = "centerpoint"


class CenterPoint(CenterDetector3D):
    """CenterPoint on voxels; every constructor option is a preset key (``presets/centerpoint.toml``).

    Args:
        class_names: names of the heatmap channels (label ``i`` = ``class_names[i]``).
        point_cloud_range: ``(x_min, y_min, z_min, x_max, y_max, z_max)`` metres.
        voxel_size: ``(vx, vy, vz)`` metres.
        max_points_per_voxel: hard voxelization cap per voxel.
        max_voxels_train / max_voxels_test: voxel caps in training / eval mode.
        backbone_channels: the four stage widths of ``VoxelResBackBone8x``.
        backbone_out_channels: its ``conv_out`` width.
        bev_*: :class:`BaseBEVBackbone` arguments.
        feature_map_stride: voxel cells per BEV output cell (8 × the BEV backbone's
            net down-sampling).
        head: :class:`CenterHead` options (``shared_channels``, ``num_conv``, loss weights,
            ``gaussian_overlap``, ``min_radius``, ``max_objects``).
        decode: :class:`CenterDecodeConfig` options.
        bn_momentum: if given, the running-statistics momentum of every BatchNorm layer
            (the published plan keeps its own: 0.01 in the backbones, 0.1 in the head).
    """

    model_name = "CenterPoint"

    def __init__(
        self,
        *,
        class_names: Sequence[str],
        point_cloud_range: Sequence[float],
        voxel_size: Sequence[float],
        max_points_per_voxel: int,
        max_voxels_train: int,
        max_voxels_test: int,
        backbone_channels: Sequence[int],
        backbone_out_channels: int,
        bev_layer_nums: Sequence[int],
        bev_layer_strides: Sequence[int],
        bev_num_filters: Sequence[int],
        bev_upsample_strides: Sequence[float],
        bev_num_upsample_filters: Sequence[int],
        feature_map_stride: int,
        head: Mapping[str, Any],
        decode: Mapping[str, Any],
        bn_momentum: float | None = None,
    ) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        if not self.class_names:
            raise ValueError("CenterPoint: class_names must not be empty")
        self.point_cloud_range = [float(v) for v in point_cloud_range]
        self.voxel_size = [float(v) for v in voxel_size]
        self.max_points_per_voxel = int(max_points_per_voxel)
        self.max_voxels = {"train": int(max_voxels_train), "test": int(max_voxels_test)}
        grid = grid_size(self.voxel_size, self.point_cloud_range)
        self.vfe = MeanVFE(num_point_features=4)
        self.backbone3d = VoxelResBackBone8x(
            in_channels=self.vfe.out_channels,
            grid_size=grid,
            channels=backbone_channels,
            out_channels=backbone_out_channels,
        )
        depth, h8, w8 = self.backbone3d.output_spatial_shape()
        self.height_compression = HeightCompression(num_bev_features=backbone_out_channels * depth)
        self.bev_backbone = BaseBEVBackbone(
            layer_nums=bev_layer_nums,
            layer_strides=bev_layer_strides,
            num_filters=bev_num_filters,
            upsample_strides=bev_upsample_strides,
            num_upsample_filters=bev_num_upsample_filters,
            input_channels=self.height_compression.out_channels,
        )
        coder = CenterBoxCoder(
            point_cloud_range=self.point_cloud_range,
            voxel_size=self.voxel_size,
            feature_map_stride=feature_map_stride,
        )
        scale = float(bev_upsample_strides[0]) / float(bev_layer_strides[0])
        bev_size = (round(h8 * scale), round(w8 * scale))
        if bev_size != coder.feature_map_size:
            raise ValueError(
                f"CenterPoint: the BEV map is {bev_size[0]} x {bev_size[1]} but feature_map_stride"
                f" {feature_map_stride} on grid {grid[:2]} gives {coder.feature_map_size}; make the"
                " grid a multiple of 8 and the stride match the BEV backbone"
            )
        self.head = CenterHead(
            in_channels=self.bev_backbone.out_channels,
            num_classes=len(self.class_names),
            coder=coder,
            decode=CenterDecodeConfig(**decode),
            **head,
        )
        set_batch_norm_momentum(self, bn_momentum)

    def bev_features(self, points: Sequence[torch.Tensor]) -> tuple[torch.Tensor, list[bool]]:
        """B clouds ``(N_i, 4)`` → BEV features ``(B, C, H, W)`` and, per sample, whether any
        voxel was occupied."""
        cap = self.max_voxels["train" if self.training else "test"]
        voxels, coords, num_points = batch_hard_voxelize(
            points, self.voxel_size, self.point_cloud_range, self.max_points_per_voxel, cap
        )
        occupied = torch.bincount(coords[:, 0].long(), minlength=len(points)) > 0
        features = self.vfe(voxels, num_points)
        sparse = self.backbone3d(features, coords, len(points))
        return self.bev_backbone(self.height_compression(sparse)), occupied.tolist()


def build(preset: str, class_names: Sequence[str], **overrides: Any) -> CenterPoint:
    """CenterPoint from the named preset of ``presets/centerpoint.toml`` and overrides."""
    config = preset_config(NAME, preset, overrides)
    try:
        model = CenterPoint(class_names=class_names, **config)
    except TypeError as exc:
        raise ValueError(f"centerpoint preset {preset!r}: {exc}") from exc
    return record_preset(model, name=NAME, preset=preset, config=config)


def detector_spec() -> DetectorSpec:
    return DetectorSpec(
        name=NAME,
        description="CenterPoint: voxels, 3D sparse residual backbone, BEV CNN, centre heatmap head",
        presets=load_presets(NAME),
        build=build,
    )
