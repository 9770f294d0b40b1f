"""PResNet-vd backbone (ResNet-vd as used by RT-DETR): depths 18, 34, 50 (and 101).

"vd" differs from the torchvision ResNet in two places: the stem is three 3×3 convolutions
(``stem_channels/2, stem_channels/2, stem_channels``, the first with stride 2) instead of one
7×7, and a stride-2 projection shortcut is ``AvgPool2d(2, 2) -> 1×1 conv -> BN`` instead of a
strided 1×1 conv. Input ``(B, 3, H, W)``; outputs the feature maps of the stages named in
``return_idx`` (default strides 8, 16, 32; for R18/R34 128, 256, 512 channels, for R50
512, 1024, 2048).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .repvgg import ConvNormLayer

__all__ = ["BLOCKS_PER_STAGE", "FrozenBatchNorm2d", "PResNet"]

BLOCKS_PER_STAGE: dict[int, tuple[int, int, int, int]] = {
    18: (2, 2, 2, 2),
    34: (3, 4, 6, 3),
    50: (3, 4, 6, 3),
    101: (3, 4, 23, 3),
}
STAGE_STRIDES = (4, 8, 16, 32)


class FrozenBatchNorm2d(nn.Module):
    """Batch norm with fixed statistics and affine parameters (buffers, never trained)."""

    def __init__(self, num_features: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("weight", torch.ones(num_features))
        self.register_buffer("bias", torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features))

    @classmethod
    def from_batch_norm(cls, bn: nn.BatchNorm2d) -> FrozenBatchNorm2d:
        frozen = cls(bn.num_features, bn.eps)
        with torch.no_grad():
            if bn.affine:
                frozen.weight.copy_(bn.weight)
                frozen.bias.copy_(bn.bias)
            if bn.running_mean is not None:
                frozen.running_mean.copy_(bn.running_mean)
                frozen.running_var.copy_(bn.running_var)
        return frozen

    def forward(self, x: Tensor) -> Tensor:
        scale = self.weight * (self.running_var + self.eps).rsqrt()
        shift = self.bias - self.running_mean * scale
        return x * scale.reshape(1, -1, 1, 1) + shift.reshape(1, -1, 1, 1)


def _shortcut(in_channels: int, out_channels: int, stride: int) -> nn.Module:
    if stride == 2:  # the "d" variant: average-pool then 1×1 conv
        return nn.Sequential(
            nn.AvgPool2d(2, 2, 0, ceil_mode=True),
            ConvNormLayer(in_channels=in_channels, out_channels=out_channels, kernel_size=1),
        )
    return ConvNormLayer(
        in_channels=in_channels, out_channels=out_channels, kernel_size=1, stride=stride
    )


class BasicBlock(nn.Module):
    """Two 3×3 convolutions with a residual (ResNet-18/34); output channels = ``width``."""

    expansion = 1

    def __init__(self, *, in_channels: int, width: int, stride: int, projection: bool) -> None:
        super().__init__()
        self.branch2a = ConvNormLayer(
            in_channels=in_channels, out_channels=width, kernel_size=3, stride=stride, act="relu"
        )
        self.branch2b = ConvNormLayer(in_channels=width, out_channels=width, kernel_size=3)
        self.short = _shortcut(in_channels, width, stride) if projection else None

    def forward(self, x: Tensor) -> Tensor:
        out = self.branch2b(self.branch2a(x))
        short = x if self.short is None else self.short(x)
        return F.relu(out + short)


class BottleNeck(nn.Module):
    """1×1 -> 3×3 (strided, "b/d" variant) -> 1×1 with a residual; output = ``4 * width``."""

    expansion = 4

    def __init__(self, *, in_channels: int, width: int, stride: int, projection: bool) -> None:
        super().__init__()
        out_channels = width * self.expansion
        self.branch2a = ConvNormLayer(
            in_channels=in_channels, out_channels=width, kernel_size=1, act="relu"
        )
        self.branch2b = ConvNormLayer(
            in_channels=width, out_channels=width, kernel_size=3, stride=stride, act="relu"
        )
        self.branch2c = ConvNormLayer(in_channels=width, out_channels=out_channels, kernel_size=1)
        self.short = _shortcut(in_channels, out_channels, stride) if projection else None

    def forward(self, x: Tensor) -> Tensor:
        out = self.branch2c(self.branch2b(self.branch2a(x)))
        short = x if self.short is None else self.short(x)
        return F.relu(out + short)


class PResNet(nn.Module):
    """ResNet-vd feature extractor.

    Args:
        depth: 18, 34, 50 or 101 (sets the block type and the default blocks per stage).
        stem_channels: output channels of the three-conv stem (64 as published).
        stage_widths: base width of the four stages (``(64, 128, 256, 512)`` as published);
            bottleneck stages output ``4 ×`` that.
        blocks_per_stage: overrides the depth's block counts (used by the ``tiny`` preset).
        return_idx: which stages (0..3, strides 4/8/16/32) to return.
        freeze_at: ``-1`` trains everything; ``k >= 0`` freezes the stem and stages ``< k``.
        freeze_norm: replace every batch norm by :class:`FrozenBatchNorm2d`.

    ``forward(images (B, 3, H, W)) -> list of (B, C_i, H / s_i, W / s_i)``.
    """

    def __init__(
        self,
        *,
        depth: int = 18,
        stem_channels: int = 64,
        stage_widths: tuple[int, ...] | list[int] = (64, 128, 256, 512),
        blocks_per_stage: tuple[int, ...] | list[int] | None = None,
        return_idx: tuple[int, ...] | list[int] = (1, 2, 3),
        freeze_at: int = -1,
        freeze_norm: bool = False,
    ) -> None:
        super().__init__()
        if depth not in BLOCKS_PER_STAGE:
            raise ValueError(
                f"PResNet depth must be one of {sorted(BLOCKS_PER_STAGE)}, got {depth}"
            )
        blocks = (
            tuple(blocks_per_stage) if blocks_per_stage is not None else BLOCKS_PER_STAGE[depth]
        )
        if len(blocks) != 4 or len(stage_widths) != 4:
            raise ValueError(
                "PResNet needs four stages: blocks_per_stage and stage_widths of length 4"
            )
        half = stem_channels // 2
        self.stem = nn.Sequential(
            ConvNormLayer(in_channels=3, out_channels=half, kernel_size=3, stride=2, act="relu"),
            ConvNormLayer(in_channels=half, out_channels=half, kernel_size=3, act="relu"),
            ConvNormLayer(in_channels=half, out_channels=stem_channels, kernel_size=3, act="relu"),
        )
        block_type: type[BasicBlock] | type[BottleNeck] = BottleNeck if depth >= 50 else BasicBlock
        self.stages = nn.ModuleList()
        channels = stem_channels
        stage_out: list[int] = []
        for stage, (count, width) in enumerate(zip(blocks, stage_widths)):
            layers = []
            for i in range(count):
                layers.append(
                    block_type(
                        in_channels=channels,
                        width=width,
                        stride=2 if (i == 0 and stage > 0) else 1,
                        projection=(i == 0),
                    )
                )
                channels = width * block_type.expansion
            self.stages.append(nn.Sequential(*layers))
            stage_out.append(channels)
        self.return_idx = tuple(return_idx)
        self.out_channels = [stage_out[i] for i in self.return_idx]
        self.out_strides = [STAGE_STRIDES[i] for i in self.return_idx]

        if freeze_at >= 0:
            for module in [self.stem, *self.stages[: min(freeze_at, 4)]]:
                for p in module.parameters():
                    p.requires_grad_(False)
        if freeze_norm:
            _freeze_batch_norms(self)

    def forward(self, images: Tensor) -> list[Tensor]:
        x = F.max_pool2d(self.stem(images), kernel_size=3, stride=2, padding=1)
        outs = []
        for i, stage in enumerate(self.stages):
            x = stage(x)
            if i in self.return_idx:
                outs.append(x)
        return outs


def _freeze_batch_norms(module: nn.Module) -> None:
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, FrozenBatchNorm2d.from_batch_norm(child))
        else:
            _freeze_batch_norms(child)
