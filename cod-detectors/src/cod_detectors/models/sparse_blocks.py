"""Building blocks shared by the sparse backbones (SECOND, CenterPoint, PillarNet).

- :func:`sparse_conv_block`: a bias-free sparse conv (submanifold or regular, 2D or 3D) +
  BatchNorm1d (eps 1e-3, momentum 0.01, OpenPCDet's) + ReLU on the features.
- :class:`SparseBasicBlock`: the residual block of two submanifold convs.
- :func:`backbone8x_output_shape`: the output grid of the 8× plans (SECOND's
  ``VoxelBackBone8x`` and CenterPoint's ``VoxelResBackBone8x`` share their strides).

Sparse tensors carry indices ``[b, z, y, x]`` (3D) or ``[b, y, x]`` (2D).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

from torch import nn

from cod_detectors.ops.batch_norm import batch_norm_rows
from cod_detectors.ops.sparse import (
    SparseConv2d,
    SparseConv3d,
    SparseConvTensor,
    SparseModule,
    SparseSequential,
    SubMConv2d,
    SubMConv3d,
)

__all__ = [
    "SparseBasicBlock",
    "SparseBatchNorm",
    "backbone8x_output_shape",
    "sparse_conv_block",
]

#: BatchNorm of the sparse backbones (OpenPCDet's ``eps=1e-3, momentum=0.01``).
SparseBatchNorm = partial(nn.BatchNorm1d, eps=1e-3, momentum=0.01)


def _norm_features(norm: nn.Module, x: SparseConvTensor) -> SparseConvTensor:
    return x.replace_feature(batch_norm_rows(norm, x.features))  # no sites too: ops/batch_norm.py


def sparse_conv_block(
    in_channels: int,
    out_channels: int,
    *,
    ndim: int,
    kind: str,
    indice_key: str,
    kernel_size: int | Sequence[int] = 3,
    stride: int | Sequence[int] = 1,
    padding: int | Sequence[int] = 1,
) -> SparseSequential:
    """Sparse conv (``kind`` ``"subm"`` or ``"regular"``, no bias) + BN + ReLU."""
    if ndim not in (2, 3):
        raise ValueError(f"sparse_conv_block: ndim must be 2 or 3, got {ndim}")
    if kind == "subm":
        conv_cls = SubMConv3d if ndim == 3 else SubMConv2d
        conv = conv_cls(
            in_channels,
            out_channels,
            kernel_size,
            padding=padding,
            bias=False,
            indice_key=indice_key,
        )
    elif kind == "regular":
        conv_cls = SparseConv3d if ndim == 3 else SparseConv2d
        conv = conv_cls(
            in_channels,
            out_channels,
            kernel_size,
            stride=stride,
            padding=padding,
            bias=False,
            indice_key=indice_key,
        )
    else:
        raise ValueError(f"sparse_conv_block: kind must be 'subm' or 'regular', got {kind!r}")
    return SparseSequential(conv, SparseBatchNorm(out_channels), nn.ReLU())


class SparseBasicBlock(SparseModule):
    """Residual block of two submanifold 3×3(×3) convs on a 2D or 3D sparse tensor.

    ``out = relu(bn2(conv2(relu(bn1(conv1(x))))) + x)``; sites and channels are unchanged.
    """

    def __init__(self, *, channels: int, ndim: int, indice_key: str) -> None:
        super().__init__()
        if ndim not in (2, 3):
            raise ValueError(f"SparseBasicBlock: ndim must be 2 or 3, got {ndim}")
        conv_cls = SubMConv3d if ndim == 3 else SubMConv2d
        self.conv1 = conv_cls(channels, channels, 3, padding=1, bias=True, indice_key=indice_key)
        self.bn1 = SparseBatchNorm(channels)
        self.conv2 = conv_cls(channels, channels, 3, padding=1, bias=True, indice_key=indice_key)
        self.bn2 = SparseBatchNorm(channels)
        self.relu = nn.ReLU()

    def forward(self, x: SparseConvTensor) -> SparseConvTensor:
        out = _norm_features(self.bn1, self.conv1(x))
        out = out.replace_feature(self.relu(out.features))
        out = _norm_features(self.bn2, self.conv2(out))
        return out.replace_feature(self.relu(out.features + x.features))


def backbone8x_output_shape(sparse_shape: Sequence[int]) -> list[int]:
    """``[D, H, W]`` left of the input grid ``[D, H, W]`` by the 8× plans (spconv's size rule).

    Three regular 3³ convs of stride 2 (z padding 1, 1, 0; y/x padding 1), then the output conv
    of kernel ``(3, 1, 1)`` and stride ``(2, 1, 1)`` without padding.
    """
    d, h, w = (int(s) for s in sparse_shape)
    for pad in (1, 1, 0):  # conv2, conv3, conv4 (z padding)
        d = (d + 2 * pad - 3) // 2 + 1
        h, w = (h - 1) // 2 + 1, (w - 1) // 2 + 1
    d = (d - 3) // 2 + 1
    return [d, h, w]
