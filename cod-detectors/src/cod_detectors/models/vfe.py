"""Voxel feature encoders: the PointPillars pillar encoder and SECOND's mean of points.

Inputs are the output of :func:`cod_detectors.ops.voxelize.batch_hard_voxelize`:
``voxels (V, P, C)`` point features zero-padded to ``P`` per voxel (columns ``x, y, z,
intensity, ...`` in the LiDAR frame), ``num_points (V,)`` and ``coords (V, 4)`` int
``[b, z, y, x]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from cod_detectors.ops.batch_norm import batch_norm_rows

__all__ = ["MeanVFE", "PFNLayer", "PillarVFE"]


class MeanVFE(nn.Module):
    """Mean of the points of each voxel: ``(V, P, C)`` → ``(V, C)``. No parameters."""

    def __init__(self, *, num_point_features: int = 4) -> None:
        super().__init__()
        self.num_point_features = int(num_point_features)
        self.out_channels = self.num_point_features

    def forward(self, voxels: torch.Tensor, num_points: torch.Tensor) -> torch.Tensor:
        total = voxels[:, :, : self.num_point_features].sum(dim=1)
        count = num_points.clamp(min=1).to(voxels.dtype)[:, None]
        return total / count


class PFNLayer(nn.Module):
    """Linear → BatchNorm1d → ReLU per point, then max over the points of each pillar.

    ``(V, P, C_in)`` → ``(V, C_out)`` for the last layer, else ``(V, P, 2 * C_half)`` with the
    pillar maximum appended to every point (``C_half = C_out // 2``).
    """

    def __init__(
        self,
        *,
        in_channels: int,
        out_channels: int,
        use_norm: bool = True,
        last_layer: bool = False,
    ) -> None:
        super().__init__()
        self.last_layer = last_layer
        width = out_channels if last_layer else out_channels // 2
        self.linear = nn.Linear(in_channels, width, bias=not use_norm)
        self.norm = nn.BatchNorm1d(width, eps=1e-3, momentum=0.01) if use_norm else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        v, p, _ = x.shape
        y = self.linear(x)
        if self.norm is not None:  # also with no pillar: see ops/batch_norm.py
            width = y.shape[2]
            y = batch_norm_rows(self.norm, y.reshape(v * p, width)).reshape(v, p, width)
        y = torch.relu(y)
        pooled = y.max(dim=1, keepdim=True).values if p > 0 else y.new_zeros((v, 1, y.shape[2]))
        if self.last_layer:
            return pooled.squeeze(1)
        return torch.cat([y, pooled.expand(-1, p, -1)], dim=2)


class PillarVFE(nn.Module):
    """PointPillars pillar feature net.

    Each point gets its features (absolute ``x, y, z`` and the rest, if ``use_absolute_xyz``,
    else only the rest), its offset to the mean of its pillar's points (3), its offset to the
    pillar's centre (3) and, if ``with_distance``, its range ``|xyz|``; padded points are zeroed;
    then :class:`PFNLayer`s map to ``num_filters[-1]`` channels. Output ``(V, num_filters[-1])``.
    """

    def __init__(
        self,
        *,
        num_point_features: int = 4,
        voxel_size: Sequence[float],
        point_cloud_range: Sequence[float],
        num_filters: Sequence[int] = (64,),
        use_norm: bool = True,
        with_distance: bool = False,
        use_absolute_xyz: bool = True,
    ) -> None:
        super().__init__()
        self.with_distance = with_distance
        self.use_absolute_xyz = use_absolute_xyz
        in_channels = num_point_features + 6 if use_absolute_xyz else num_point_features + 3
        if with_distance:
            in_channels += 1
        widths = [in_channels, *[int(f) for f in num_filters]]
        self.layers = nn.ModuleList(
            PFNLayer(
                in_channels=widths[i],
                out_channels=widths[i + 1],
                use_norm=use_norm,
                last_layer=i == len(widths) - 2,
            )
            for i in range(len(widths) - 1)
        )
        self.out_channels = widths[-1]
        vs = [float(v) for v in voxel_size]
        pr = [float(v) for v in point_cloud_range]
        # centre of voxel (0, 0, 0) and the voxel size, both (x, y, z)
        self.register_buffer(
            "voxel_origin", torch.tensor([pr[i] + vs[i] / 2 for i in range(3)]), persistent=False
        )
        self.register_buffer("voxel_size", torch.tensor(vs), persistent=False)

    def forward(
        self, voxels: torch.Tensor, num_points: torch.Tensor, coords: torch.Tensor
    ) -> torch.Tensor:
        p = voxels.shape[1]
        xyz = voxels[:, :, :3]
        count = num_points.clamp(min=1).to(voxels.dtype)[:, None, None]
        f_cluster = xyz - xyz.sum(dim=1, keepdim=True) / count
        centre = coords[:, [3, 2, 1]].to(voxels.dtype) * self.voxel_size + self.voxel_origin
        f_center = xyz - centre[:, None, :]
        parts = [voxels if self.use_absolute_xyz else voxels[:, :, 3:], f_cluster, f_center]
        if self.with_distance:
            parts.append(xyz.norm(dim=2, keepdim=True))
        features = torch.cat(parts, dim=2)
        mask = torch.arange(p, device=voxels.device)[None, :] < num_points[:, None]
        features = features * mask[..., None].to(features.dtype)
        for layer in self.layers:
            features = layer(features)
        return features
