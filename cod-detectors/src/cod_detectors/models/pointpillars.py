"""PointPillars (Lang et al., 2019) with OpenPCDet's KITTI layer plan as the ``kitti`` preset.

Pillars (hard voxelization with one z layer) → :class:`PillarVFE` → :class:`PointPillarsScatter`
(BEV pseudo-image) → :class:`BaseBEVBackbone` → :class:`AnchorHeadSingle`. Presets are the
tables of ``cod_detectors/presets/pointpillars.toml``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch

from cod_core.plugins.specs import DetectorSpec
from cod_core.presets import record_preset
from cod_detectors.models.anchor_detector import AnchorDetector3D
from cod_detectors.models.bev_backbone import BaseBEVBackbone
from cod_detectors.models.pillar_scatter import PointPillarsScatter
from cod_detectors.models.preset_config import ANCHOR_TABLES, preset_config
from cod_detectors.models.vfe import PillarVFE
from cod_detectors.presets import load_presets

__all__ = ["PointPillars", "build", "detector_spec"]


class PointPillars(AnchorDetector3D):
    """PointPillars; ``config`` is a merged preset table (``vfe``, ``backbone_2d``, ``head``)."""

    model_name = "pointpillars"

    def __init__(self, *, config: Mapping[str, Any], class_names: Sequence[str]) -> None:
        super().__init__(config=config, class_names=class_names)
        if self.grid_size[2] != 1:
            raise ValueError(
                f"pointpillars: the voxel grid must have one z layer, got {self.grid_size[2]}"
                f" (voxel_size {self.voxel_size}, range {self.point_cloud_range})"
            )
        self.vfe = PillarVFE(
            num_point_features=self.num_point_features,
            voxel_size=self.voxel_size,
            point_cloud_range=self.point_cloud_range,
            **dict(self.config["vfe"]),
        )
        self.scatter = PointPillarsScatter(
            num_bev_features=self.vfe.out_channels, grid_size=(self.grid_size[0], self.grid_size[1])
        )
        self.backbone_2d = BaseBEVBackbone(
            input_channels=self.vfe.out_channels, **dict(self.config["backbone_2d"])
        )
        self.head = self.build_head(self.backbone_2d.out_channels)

    def bev_features(
        self, voxels: torch.Tensor, coords: torch.Tensor, num_points: torch.Tensor, batch_size: int
    ) -> torch.Tensor:
        pillars = self.vfe(voxels, num_points, coords)
        return self.backbone_2d(self.scatter(pillars, coords, batch_size))


def build(preset: str, class_names: Sequence[str], **overrides: Any) -> PointPillars:
    """PointPillars from preset ``preset`` with ``overrides`` merged into its table."""
    config = preset_config("pointpillars", preset, overrides, open_tables=ANCHOR_TABLES)
    model = PointPillars(config=config, class_names=class_names)
    return record_preset(model, name="pointpillars", preset=preset, config=config)


def detector_spec() -> DetectorSpec:
    """The registered PointPillars detector."""
    return DetectorSpec(
        name="pointpillars",
        description="PointPillars: pillar encoder, BEV CNN, anchor head (OpenPCDet KITTI plan)",
        presets=load_presets("pointpillars"),
        build=build,
    )
