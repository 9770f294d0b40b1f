"""The 2D bird's-eye-view backbone of PointPillars / SECOND (OpenPCDet's ``BaseBEVBackbone``).

Input ``(B, input_channels, H, W)``, the BEV map (rows along LiDAR y, columns along x). Stage
``i`` is a 3×3 conv with stride ``layer_strides[i]`` and ``layer_nums[i]`` 3×3 convs, each
followed by BatchNorm (eps 1e-3, momentum 0.01) and ReLU. Each stage's output is upsampled by
``upsample_strides[i]`` (a transposed conv of kernel = stride; a strided conv when the stride
is below 1) to ``num_upsample_filters[i]`` channels, and the results are concatenated, so
the output is ``(B, sum(num_upsample_filters), H / s, W / s)`` with
``s = layer_strides[0] / upsample_strides[0]`` (the stages must upsample to one resolution).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["BaseBEVBackbone"]


def _bn(channels: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(channels, eps=1e-3, momentum=0.01)


class BaseBEVBackbone(nn.Module):
    """Multi-stage 2D CNN with an upsample-and-concatenate neck (see the module docstring)."""

    def __init__(
        self,
        *,
        layer_nums: Sequence[int],
        layer_strides: Sequence[int],
        num_filters: Sequence[int],
        upsample_strides: Sequence[float] = (),
        num_upsample_filters: Sequence[int] = (),
        input_channels: int,
    ) -> None:
        super().__init__()
        if not len(layer_nums) == len(layer_strides) == len(num_filters):
            raise ValueError(
                "BaseBEVBackbone: layer_nums, layer_strides and num_filters need equal lengths,"
                f" got {list(layer_nums)}, {list(layer_strides)}, {list(num_filters)}"
            )
        if len(upsample_strides) != len(num_upsample_filters) or len(upsample_strides) not in (
            0,
            len(layer_nums),
        ):
            raise ValueError(
                "BaseBEVBackbone: upsample_strides and num_upsample_filters need one entry per"
                f" stage (or none), got {list(upsample_strides)}, {list(num_upsample_filters)}"
            )
        widths = [int(input_channels), *[int(f) for f in num_filters]]
        self.blocks = nn.ModuleList()
        self.deblocks = nn.ModuleList()
        for i, (n, stride) in enumerate(zip(layer_nums, layer_strides)):
            layers: list[nn.Module] = [
                nn.Conv2d(widths[i], widths[i + 1], 3, stride=int(stride), padding=1, bias=False),
                _bn(widths[i + 1]),
                nn.ReLU(),
            ]
            for _ in range(int(n)):
                layers += [
                    nn.Conv2d(widths[i + 1], widths[i + 1], 3, padding=1, bias=False),
                    _bn(widths[i + 1]),
                    nn.ReLU(),
                ]
            self.blocks.append(nn.Sequential(*layers))
            if upsample_strides:
                up, out = float(upsample_strides[i]), int(num_upsample_filters[i])
                if up >= 1:
                    k = round(up)
                    conv: nn.Module = nn.ConvTranspose2d(
                        widths[i + 1], out, k, stride=k, bias=False
                    )
                else:
                    k = round(1 / up)
                    conv = nn.Conv2d(widths[i + 1], out, k, stride=k, bias=False)
                self.deblocks.append(nn.Sequential(conv, _bn(out), nn.ReLU()))
        self.out_channels = sum(int(c) for c in num_upsample_filters) or widths[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ups = []
        for i, block in enumerate(self.blocks):
            x = block(x)
            if self.deblocks:
                ups.append(self.deblocks[i](x))
        if not ups:
            return x
        return torch.cat(ups, dim=1) if len(ups) > 1 else ups[0]
