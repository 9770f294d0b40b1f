"""Fold the z axis of a 3D sparse feature map into channels: the BEV map of SECOND-style models."""

from __future__ import annotations

import torch
from torch import nn

from cod_detectors.ops.sparse import SparseConvTensor

__all__ = ["HeightCompression"]


class HeightCompression(nn.Module):
    """Sparse ``(B, C, D, H, W)`` → dense BEV ``(B, C * D, H, W)`` (channel ``c * D + d``).

    ``num_bev_features`` is the expected ``C * D``; a mismatch is a clear error.
    """

    def __init__(self, *, num_bev_features: int) -> None:
        super().__init__()
        self.num_bev_features = int(num_bev_features)
        self.out_channels = self.num_bev_features

    def forward(self, x: SparseConvTensor) -> torch.Tensor:
        dense = x.dense()  # (B, C, D, H, W)
        b, c, d, h, w = dense.shape
        if c * d != self.num_bev_features:
            raise ValueError(
                f"HeightCompression: {c} channels × {d} z cells = {c * d}, expected"
                f" num_bev_features={self.num_bev_features}"
            )
        return dense.reshape(b, c * d, h, w)
