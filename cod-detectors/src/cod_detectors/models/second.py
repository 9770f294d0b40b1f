"""SECOND (Yan et al., 2018) with OpenPCDet's KITTI layer plan as the ``kitti`` preset.

Voxels → :class:`MeanVFE` → :class:`VoxelBackBone8x` (sparse 3D, our sparse conv) →
:class:`HeightCompression` → :class:`BaseBEVBackbone` → :class:`AnchorHeadSingle` at stride 8.
Presets are the tables of ``cod_detectors/presets/second.toml``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from cod_core.plugins.specs import DetectorSpec
from cod_core.presets import record_preset
from cod_detectors.models.anchor_detector import AnchorDetector3D
from cod_detectors.models.backbone3d import VoxelBackBone8x
from cod_detectors.models.bev_backbone import BaseBEVBackbone
from cod_detectors.models.height_compression import HeightCompression
from cod_detectors.models.preset_config import ANCHOR_TABLES, preset_config
from cod_detectors.models.vfe import MeanVFE
from cod_detectors.presets import load_presets

__all__ = ["SECOND", "build", "detector_spec"]


class SECOND(AnchorDetector3D):
    """SECOND; ``config`` is a merged preset table (``backbone_3d``, ``backbone_2d``, ``head``)."""

    model_name = "second"

    def __init__(self, *, config: Mapping[str, Any], class_names: Sequence[str]) -> None:
        super().__init__(config=config, class_names=class_names)
        self.vfe = MeanVFE(num_point_features=self.num_point_features)
        self.backbone_3d = VoxelBackBone8x(
            input_channels=self.vfe.out_channels,
            grid_size=self.grid_size,
            **dict(self.config["backbone_3d"]),
        )
        num_bev = self.backbone_3d.out_channels * self.backbone_3d.output_depth()
        expected = int(self.config.get("num_bev_features", num_bev))
        if expected != num_bev:
            raise ValueError(
                f"second: num_bev_features {expected} but the 3D backbone gives"
                f" {self.backbone_3d.out_channels} channels × {self.backbone_3d.output_depth()}"
                f" z cells = {num_bev} (grid {self.grid_size})"
            )
        self.map_to_bev = HeightCompression(num_bev_features=num_bev)
        self.backbone_2d = BaseBEVBackbone(
            input_channels=num_bev, **dict(self.config["backbone_2d"])
        )
        self.head = self.build_head(self.backbone_2d.out_channels)

    def bev_features(
        self, voxels: torch.Tensor, coords: torch.Tensor, num_points: torch.Tensor, batch_size: int
    ) -> torch.Tensor:
        features = self.vfe(voxels, num_points)
        sparse = self.backbone_3d(features, coords, batch_size)
        return self.backbone_2d(self.map_to_bev(sparse))


def build(preset: str, class_names: Sequence[str], **overrides: Any) -> SECOND:
    """SECOND from preset ``preset`` with ``overrides`` merged into its table."""
    config = preset_config("second", preset, overrides, open_tables=ANCHOR_TABLES)
    model = SECOND(config=config, class_names=class_names)
    return record_preset(model, name="second", preset=preset, config=config)


def detector_spec() -> DetectorSpec:
    """The registered SECOND detector."""
    return DetectorSpec(
        name="second",
        description="SECOND: mean VFE, sparse 3D backbone (8x), BEV CNN, anchor head (OpenPCDet KITTI plan)",
        presets=load_presets("second"),
        build=build,
    )
