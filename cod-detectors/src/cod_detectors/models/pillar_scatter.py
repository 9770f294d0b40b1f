"""Scatter pillar features onto the dense BEV canvas (PointPillars' pseudo-image)."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["PointPillarsScatter"]


class PointPillarsScatter(nn.Module):
    """``(V, C)`` pillar features at ``coords (V, 4)`` ``[b, z, y, x]`` → ``(B, C, ny, nx)``.

    Cells without a pillar are zero. ``grid_size`` is ``(nx, ny)`` (the voxel grid's x and y);
    z must be a single layer.
    """

    def __init__(self, *, num_bev_features: int, grid_size: tuple[int, int]) -> None:
        super().__init__()
        self.num_bev_features = int(num_bev_features)
        self.nx, self.ny = (int(g) for g in grid_size)
        self.out_channels = self.num_bev_features

    def forward(
        self, pillar_features: torch.Tensor, coords: torch.Tensor, batch_size: int
    ) -> torch.Tensor:
        c = pillar_features.shape[1]
        if c != self.num_bev_features:
            raise ValueError(
                f"PointPillarsScatter: expected {self.num_bev_features} channels, got {c}"
            )
        canvas = pillar_features.new_zeros((batch_size, self.ny * self.nx, c))
        # also with no pillar: the canvas stays in the pillar encoder's autograd graph (a rank
        # of a distributed run must give every parameter a gradient, see ops/batch_norm.py)
        coords = coords.long()
        flat = coords[:, 2] * self.nx + coords[:, 3]
        canvas = canvas.index_put((coords[:, 0], flat), pillar_features)
        return canvas.permute(0, 2, 1).reshape(batch_size, c, self.ny, self.nx)
