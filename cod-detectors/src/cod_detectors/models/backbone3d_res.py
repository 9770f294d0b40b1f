"""CenterPoint's 3D sparse residual backbone (``VoxelResBackBone8x``) and its residual block.

Input: a 3D :class:`SparseConvTensor` of voxel features on the grid ``[gz + 1, gy, gx]``
(indices ``[b, z, y, x]``; the extra z layer follows OpenPCDet/SECOND). Plan (channels
``c1..c4`` = 16, 32, 64, 128 in the published network; BN eps 1e-3, momentum 0.01):

- ``conv_input``: submanifold 3³ conv ``in → c1`` (no bias) + BN + ReLU;
- ``conv1``: 2 residual blocks at ``c1`` (stride 1);
- ``conv2``/``conv3``: regular 3³ conv stride 2 padding 1 to ``c2``/``c3`` + BN + ReLU, then 2
  residual blocks;
- ``conv4``: regular 3³ conv stride 2 padding ``(0, 1, 1)`` to ``c4`` + BN + ReLU, 2 blocks;
- ``conv_out``: regular conv ``c4 → out`` kernel ``(3, 1, 1)`` stride ``(2, 1, 1)`` padding 0
  + BN + ReLU.

x and y are downsampled 8×; z from 41 (KITTI, 0.1 m) to 2, so height compression gives
``out × 2`` = 256 BEV channels. A residual block is two submanifold 3³ convs (with bias) + BN,
ReLU between them, the input added before the last ReLU.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from cod_detectors.models.sparse_blocks import (
    SparseBasicBlock,
    backbone8x_output_shape,
    sparse_conv_block,
)
from cod_detectors.ops.sparse import SparseConvTensor, SparseSequential

__all__ = ["SparseBasicBlock", "VoxelResBackBone8x"]


class VoxelResBackBone8x(nn.Module):
    """CenterPoint's residual 3D sparse backbone, 8× down in x and y (see the module docstring).

    Args:
        in_channels: voxel feature channels (4 from a mean VFE on x, y, z, intensity).
        grid_size: voxel grid ``(gx, gy, gz)``; the sparse grid is ``[gz + 1, gy, gx]``.
        channels: ``(c1, c2, c3, c4)`` of the four stages.
        out_channels: channels of ``conv_out``.
    """

    def __init__(
        self,
        *,
        in_channels: int,
        grid_size: Sequence[int],
        channels: Sequence[int] = (16, 32, 64, 128),
        out_channels: int = 128,
    ) -> None:
        super().__init__()
        if len(channels) != 4:
            raise ValueError(f"VoxelResBackBone8x: channels needs 4 values, got {list(channels)}")
        if len(grid_size) != 3:
            raise ValueError(f"VoxelResBackBone8x: grid_size must be (gx, gy, gz), got {grid_size}")
        gx, gy, gz = (int(g) for g in grid_size)
        self.sparse_shape = [gz + 1, gy, gx]
        c1, c2, c3, c4 = (int(c) for c in channels)
        self.conv_input = sparse_conv_block(
            in_channels, c1, ndim=3, kind="subm", indice_key="subm1"
        )
        self.conv1 = SparseSequential(
            SparseBasicBlock(channels=c1, ndim=3, indice_key="res1"),
            SparseBasicBlock(channels=c1, ndim=3, indice_key="res1"),
        )
        stages = []
        for i, (cin, cout, pad) in enumerate(
            [(c1, c2, 1), (c2, c3, 1), (c3, c4, (0, 1, 1))], start=2
        ):
            stages.append(
                SparseSequential(
                    sparse_conv_block(
                        cin,
                        cout,
                        ndim=3,
                        kind="regular",
                        stride=2,
                        padding=pad,
                        indice_key=f"spconv{i}",
                    ),
                    SparseBasicBlock(channels=cout, ndim=3, indice_key=f"res{i}"),
                    SparseBasicBlock(channels=cout, ndim=3, indice_key=f"res{i}"),
                )
            )
        self.conv2, self.conv3, self.conv4 = stages
        self.conv_out = sparse_conv_block(
            c4,
            out_channels,
            ndim=3,
            kind="regular",
            kernel_size=(3, 1, 1),
            stride=(2, 1, 1),
            padding=0,
            indice_key="spconv_down2",
        )
        self.out_channels = int(out_channels)
        if min(self.output_spatial_shape()) < 1:
            raise ValueError(
                f"VoxelResBackBone8x: grid {[gx, gy, gz]} is too small for 8x down-sampling (the"
                f" output would be {self.output_spatial_shape()}); use more z layers (KITTI: 40)"
            )

    def output_spatial_shape(self) -> list[int]:
        """``[D, H, W]`` of the output grid (spconv's output-size rule per stage)."""
        return backbone8x_output_shape(self.sparse_shape)

    def forward(
        self, voxel_features: torch.Tensor, voxel_coords: torch.Tensor, batch_size: int
    ) -> SparseConvTensor:
        """``(V, C_in)`` features at ``(V, 4)`` int ``[b, z, y, x]`` → sparse output tensor."""
        x = SparseConvTensor(voxel_features, voxel_coords.int(), self.sparse_shape, batch_size)
        x = self.conv_input(x)
        x = self.conv1(x)
        x = self.conv2(x)
        x = self.conv3(x)
        x = self.conv4(x)
        return self.conv_out(x)
