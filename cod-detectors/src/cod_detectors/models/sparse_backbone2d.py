"""PillarNet's sparse 2D backbone (OpenPCDet's ``PillarBackBone8x``) on a pillar grid.

Input: a 2D :class:`SparseConvTensor` of pillar features, indices ``[b, y, x]`` on the grid
``[gy, gx]``. Plan (channels ``c1..c4`` = 32, 64, 128, 256 and ``c5`` = 256 published; sparse
BN1d / dense BN2d with eps 1e-3, momentum 0.01; convs without bias):

- ``conv1``: two submanifold 3×3 convs at ``c1`` (+ BN + ReLU each);
- ``conv2``..``conv4``: a regular 3×3 sparse conv stride 2 padding 1 to ``c2``/``c3``/``c4``,
  then two submanifold 3×3 convs (each + BN + ReLU);
- ``conv4`` is made dense, then ``conv5``: a dense 3×3 conv stride 2 padding 1 to ``c5`` and two
  dense 3×3 convs (each + BN + ReLU).

Outputs the dense stride-8 map ``x_conv4 (B, c4, ⌈gy/8⌉, ⌈gx/8⌉)`` and the stride-16 map
``x_conv5 (B, c5, ⌈gy/16⌉, ⌈gx/16⌉)`` that the PillarNet neck fuses.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import torch
from torch import nn

from cod_detectors.models.sparse_blocks import sparse_conv_block
from cod_detectors.ops.sparse import SparseConvTensor, SparseSequential

DenseBatchNorm = partial(nn.BatchNorm2d, eps=1e-3, momentum=0.01)


def dense_conv_block(in_channels: int, out_channels: int, *, stride: int = 1) -> nn.Sequential:
    """3×3 conv (padding 1, no bias) + BN + ReLU."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False),
        DenseBatchNorm(out_channels),
        nn.ReLU(),
    )


class PillarSparseBackbone2d(nn.Module):
    """PillarNet's sparse 2D backbone; see the module docstring.

    Args:
        in_channels: pillar feature channels (32 from the dynamic pillar encoder).
        grid_size: pillar grid ``(gx, gy)``; both must be multiples of 16 so that the stride-16
            map upsampled 2× lines up with the stride-8 map.
        channels: ``(c1, c2, c3, c4)``.
        dense_channels: ``c5``.
    """

    def __init__(
        self,
        *,
        in_channels: int,
        grid_size: Sequence[int],
        channels: Sequence[int] = (32, 64, 128, 256),
        dense_channels: int = 256,
    ) -> None:
        super().__init__()
        if len(channels) != 4:
            raise ValueError(
                f"PillarSparseBackbone2d: channels needs 4 values, got {list(channels)}"
            )
        gx, gy = (int(g) for g in grid_size[:2])
        if gx % 16 or gy % 16:
            raise ValueError(
                f"PillarSparseBackbone2d: the pillar grid ({gx} x {gy}) must be a multiple of 16"
                " in x and y (choose point_cloud_range / voxel_size accordingly)"
            )
        self.sparse_shape = [gy, gx]
        c1, c2, c3, c4 = (int(c) for c in channels)
        self.conv1 = SparseSequential(
            sparse_conv_block(in_channels, c1, ndim=2, kind="subm", indice_key="subm1"),
            sparse_conv_block(c1, c1, ndim=2, kind="subm", indice_key="subm1"),
        )
        stages = []
        for i, (cin, cout) in enumerate([(c1, c2), (c2, c3), (c3, c4)], start=2):
            stages.append(
                SparseSequential(
                    sparse_conv_block(
                        cin, cout, ndim=2, kind="regular", stride=2, indice_key=f"spconv{i}"
                    ),
                    sparse_conv_block(cout, cout, ndim=2, kind="subm", indice_key=f"subm{i}"),
                    sparse_conv_block(cout, cout, ndim=2, kind="subm", indice_key=f"subm{i}"),
                )
            )
        self.conv2, self.conv3, self.conv4 = stages
        c5 = int(dense_channels)
        self.conv5 = nn.Sequential(
            dense_conv_block(c4, c5, stride=2),
            dense_conv_block(c5, c5),
            dense_conv_block(c5, c5),
        )
        self.out_channels = (c4, c5)

    def forward(
        self, pillar_features: torch.Tensor, pillar_coords: torch.Tensor, batch_size: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(P, C)`` features at ``(P, 3)`` ``[b, y, x]`` → ``(x_conv4, x_conv5)`` dense maps."""
        x = SparseConvTensor(pillar_features, pillar_coords.int(), self.sparse_shape, batch_size)
        x = self.conv4(self.conv3(self.conv2(self.conv1(x))))
        x_conv4 = x.dense()
        return x_conv4, self.conv5(x_conv4)
