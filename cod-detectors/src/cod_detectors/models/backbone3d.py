"""SECOND's 3D sparse backbone, ``VoxelBackBone8x`` (OpenPCDet's layer plan), on our sparse conv.

Input: voxel features ``(V, C)`` and ``coords (V, 4)`` int32 ``[b, z, y, x]`` on the voxel
grid ``grid_size = [gx, gy, gz]``. The sparse grid is ``[gz + 1, gy, gx]`` (one extra z layer,
as OpenPCDet, so that KITTI's 40 z-voxels end in 2 after the four z-strides).

Plan, with ``channels = (c1, c2, c3, c4)`` (KITTI: 16, 32, 64, 64) and ``out_channels``
(KITTI: 128); every conv has no bias and is followed by BatchNorm1d (eps 1e-3, momentum 0.01)
and ReLU:

- input: submanifold 3×3×3, ``C → c1``; stage 1: one submanifold ``c1 → c1``;
- stage 2: regular 3×3×3 stride 2 padding 1 to ``c2`` + 2 submanifold;
- stage 3: the same to ``c3`` + 2 submanifold;
- stage 4: regular stride 2 padding ``(0, 1, 1)`` to ``c4`` + 2 submanifold;
- output: regular ``c4 → out_channels``, kernel ``(3, 1, 1)``, stride ``(2, 1, 1)``, no padding.

Output: a :class:`SparseConvTensor` at stride 8 in y and x (``.dense()`` is
``(B, out_channels, D, gy / 8, gx / 8)``); :meth:`forward_stages` also returns the four
stage outputs (strides 1, 2, 4, 8).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from cod_detectors.models.sparse_blocks import backbone8x_output_shape, sparse_conv_block
from cod_detectors.ops.sparse import SparseConvTensor, SparseSequential

__all__ = ["VoxelBackBone8x"]


def _subm(in_channels: int, out_channels: int, indice_key: str) -> SparseSequential:
    return sparse_conv_block(in_channels, out_channels, ndim=3, kind="subm", indice_key=indice_key)


def _down(
    in_channels: int, out_channels: int, indice_key: str, padding: int | Sequence[int] = 1
) -> SparseSequential:
    return sparse_conv_block(
        in_channels,
        out_channels,
        ndim=3,
        kind="regular",
        stride=2,
        padding=padding,
        indice_key=indice_key,
    )


class VoxelBackBone8x(nn.Module):
    """The 8× downsampling sparse 3D backbone of SECOND (see the module docstring)."""

    def __init__(
        self,
        *,
        input_channels: int,
        grid_size: Sequence[int],
        channels: Sequence[int] = (16, 32, 64, 64),
        out_channels: int = 128,
    ) -> None:
        super().__init__()
        if len(channels) != 4:
            raise ValueError(f"VoxelBackBone8x: channels needs 4 entries, got {list(channels)}")
        c1, c2, c3, c4 = (int(c) for c in channels)
        gx, gy, gz = (int(g) for g in grid_size)
        self.sparse_shape = [gz + 1, gy, gx]
        self.conv_input = _subm(input_channels, c1, "subm1")
        self.conv1 = SparseSequential(_subm(c1, c1, "subm1"))
        self.conv2 = SparseSequential(
            _down(c1, c2, "spconv2"), _subm(c2, c2, "subm2"), _subm(c2, c2, "subm2")
        )
        self.conv3 = SparseSequential(
            _down(c2, c3, "spconv3"), _subm(c3, c3, "subm3"), _subm(c3, c3, "subm3")
        )
        self.conv4 = SparseSequential(
            _down(c3, c4, "spconv4", padding=(0, 1, 1)),
            _subm(c4, c4, "subm4"),
            _subm(c4, c4, "subm4"),
        )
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

    def output_depth(self) -> int:
        """Number of z cells left after the backbone (the height that HeightCompression folds)."""
        return backbone8x_output_shape(self.sparse_shape)[0]

    def forward_stages(
        self, voxel_features: torch.Tensor, coords: torch.Tensor, batch_size: int
    ) -> tuple[SparseConvTensor, dict[str, SparseConvTensor]]:
        """The output and the stage outputs ``x_conv1`` … ``x_conv4``."""
        x = SparseConvTensor(voxel_features, coords.to(torch.int32), self.sparse_shape, batch_size)
        x = self.conv_input(x)
        x1 = self.conv1(x)
        x2 = self.conv2(x1)
        x3 = self.conv3(x2)
        x4 = self.conv4(x3)
        stages = {"x_conv1": x1, "x_conv2": x2, "x_conv3": x3, "x_conv4": x4}
        return self.conv_out(x4), stages

    def forward(
        self, voxel_features: torch.Tensor, coords: torch.Tensor, batch_size: int
    ) -> SparseConvTensor:
        """Voxel features (V, C) and coords (V, 4) ``[b, z, y, x]`` → the stride-8 sparse tensor."""
        return self.forward_stages(voxel_features, coords, batch_size)[0]
