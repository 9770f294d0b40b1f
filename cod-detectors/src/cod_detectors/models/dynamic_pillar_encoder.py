"""PillarNet's dynamic pillar encoder: every point, no pillar or point caps, to sparse pillars.

Points ``(N_i, 4)`` (x, y, z, intensity, LiDAR frame) are binned into BEV pillars of
``voxel_size[:2]`` over ``point_cloud_range`` (one pillar spans all of its z). Points outside
the x-y range are dropped; points outside the z range too, unless
``keep_points_outside_z_range`` (OpenPCDet's KITTI pipeline crops x and y only, so its
``DynamicPillarVFESimple2D`` sees them). Each point gets the features

- its absolute ``x, y, z, intensity`` (``use_absolute_xyz``; else intensity only),
- its offset from the pillar's centre ``(x - xc, y - yc, z - zc)``, ``zc`` the z reference:
  ``z_min + vz / 2`` when ``voxel_size`` has a third value ``vz`` (OpenPCDet's
  ``DynamicPillarVFESimple2D`` with the dataset's voxel height), else the middle of the z range,
- optionally its offset from the mean of its pillar's points (``use_cluster_xyz``),
- optionally its range ``‖(x, y, z)‖`` (``with_distance``),

then PFN layers: ``Linear`` (no bias) + BN1d (eps 1e-3, momentum 0.01) + ReLU, a max over the
pillar's points; every layer but the last has half the width and concatenates the pillar max
back to each point (PointPillars' / OpenPCDet's ``PFNLayerV2``).

Output: pillar features ``(P, C)`` and pillar indices ``(P, 3)`` int32 ``[b, y, x]`` sorted
by ``(b, y, x)`` (deterministic), on the grid ``[gy, gx]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from cod_detectors.ops.batch_norm import batch_norm_rows
from cod_detectors.ops.voxelize import (
    batch_dynamic_voxelize,
    grid_size,
    scatter_max,
    scatter_mean,
    unique_voxels,
)


class PFNLayer(nn.Module):
    """Point-wise linear + BN + ReLU, then a max over each pillar's points."""

    def __init__(self, *, in_channels: int, out_channels: int, last: bool) -> None:
        super().__init__()
        self.last = bool(last)
        width = out_channels if self.last else out_channels // 2
        self.linear = nn.Linear(in_channels, width, bias=False)
        self.norm = nn.BatchNorm1d(width, eps=1e-3, momentum=0.01)
        self.relu = nn.ReLU()

    def forward(self, x: torch.Tensor, inverse: torch.Tensor, num_pillars: int) -> torch.Tensor:
        """``(N, C_in)`` point features, ``(N,)`` pillar of each point → ``(P, C)`` or ``(N, C)``."""
        x = self.relu(batch_norm_rows(self.norm, self.linear(x)))  # N = 0 too: ops/batch_norm.py
        pooled = scatter_max(x, inverse, num_pillars)
        if self.last:
            return pooled
        return torch.cat([x, pooled[inverse]], dim=1)


class DynamicPillarEncoder(nn.Module):
    """Dynamic pillar feature encoder (see the module docstring).

    Args:
        voxel_size: ``(vx, vy)`` or ``(vx, vy, vz)`` metres; ``vz`` only sets the z reference
            of the centre offsets (a pillar always spans the whole z range).
        point_cloud_range: ``(x_min, y_min, z_min, x_max, y_max, z_max)``.
        in_channels: point columns (4: x, y, z, intensity).
        keep_points_outside_z_range: bin points by x and y only (see the module docstring).
        num_filters: PFN widths; PillarNet uses ``(32,)``.
    """

    def __init__(
        self,
        *,
        voxel_size: Sequence[float],
        point_cloud_range: Sequence[float],
        in_channels: int = 4,
        num_filters: Sequence[int] = (32,),
        use_absolute_xyz: bool = True,
        use_cluster_xyz: bool = True,
        with_distance: bool = False,
        keep_points_outside_z_range: bool = False,
    ) -> None:
        super().__init__()
        prange = [float(v) for v in point_cloud_range]
        if len(prange) != 6:
            raise ValueError(
                f"DynamicPillarEncoder: point_cloud_range needs 6 numbers, got {prange}"
            )
        if in_channels < 3:
            raise ValueError(f"DynamicPillarEncoder: in_channels must be >= 3, got {in_channels}")
        if len(num_filters) < 1:
            raise ValueError("DynamicPillarEncoder: num_filters needs at least one width")
        self.point_cloud_range = prange
        self.voxel_size = [float(voxel_size[0]), float(voxel_size[1]), prange[5] - prange[2]]
        vz = float(voxel_size[2]) if len(voxel_size) > 2 else self.voxel_size[2]
        self.z_reference = prange[2] + vz / 2
        gx, gy, _ = grid_size(self.voxel_size, prange)
        self.grid_size = (gx, gy)
        self.in_channels = int(in_channels)
        self.use_absolute_xyz = bool(use_absolute_xyz)
        self.use_cluster_xyz = bool(use_cluster_xyz)
        self.with_distance = bool(with_distance)
        self.keep_points_outside_z_range = bool(keep_points_outside_z_range)
        channels = (in_channels if use_absolute_xyz else in_channels - 3) + 3
        channels += 3 if use_cluster_xyz else 0
        channels += 1 if with_distance else 0
        widths = [channels, *(int(f) for f in num_filters)]
        self.pfn_layers = nn.ModuleList(
            PFNLayer(in_channels=widths[i], out_channels=widths[i + 1], last=i == len(widths) - 2)
            for i in range(len(widths) - 1)
        )
        self.out_channels = widths[-1]

    @property
    def spatial_shape(self) -> list[int]:
        """``[gy, gx]`` of the pillar grid."""
        return [self.grid_size[1], self.grid_size[0]]

    def forward(self, points: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """B clouds ``(N_i, C)`` → ``(features (P, C_out), coords (P, 3) int32 [b, y, x])``."""
        for i, p in enumerate(points):
            if p.dim() != 2 or p.shape[1] != self.in_channels:
                raise ValueError(
                    f"DynamicPillarEncoder: sample {i}: points must be (N, {self.in_channels}),"
                    f" got {tuple(p.shape)}"
                )
        clouds = list(points)
        if self.keep_points_outside_z_range:
            # bin by x and y only: every point sits in the middle of the z range for binning
            z_mid = (self.point_cloud_range[2] + self.point_cloud_range[5]) / 2
            binned = [
                torch.cat([p[:, :2], torch.full_like(p[:, 2:3], z_mid), p[:, 3:]], dim=1)
                for p in clouds
            ]
            _, coords = batch_dynamic_voxelize(binned, self.voxel_size, self.point_cloud_range)
            pts = torch.cat(clouds)
        else:
            pts, coords = batch_dynamic_voxelize(clouds, self.voxel_size, self.point_cloud_range)
        voxel_coords, inverse = unique_voxels(coords)
        keep = inverse >= 0
        pts, inverse = pts[keep], inverse[keep]
        num_pillars = int(voxel_coords.shape[0])
        xyz = pts[:, :3]
        cell = voxel_coords[inverse].to(xyz.dtype)  # (N, 4) [b, z, y, x]
        x_min, y_min = self.point_cloud_range[:2]
        vx, vy = self.voxel_size[:2]
        center = torch.stack(
            [
                (cell[:, 3] + 0.5) * vx + x_min,
                (cell[:, 2] + 0.5) * vy + y_min,
                torch.full_like(cell[:, 0], self.z_reference),
            ],
            dim=1,
        )
        features = [pts if self.use_absolute_xyz else pts[:, 3:], xyz - center]
        if self.use_cluster_xyz:
            features.append(xyz - scatter_mean(xyz, inverse, num_pillars)[inverse])
        if self.with_distance:
            features.append(xyz.norm(dim=1, keepdim=True))
        x = torch.cat(features, dim=1)
        for layer in self.pfn_layers:
            x = layer(x, inverse, num_pillars)
        pillar_coords = voxel_coords[:, [0, 2, 3]].contiguous()
        return x, pillar_coords
