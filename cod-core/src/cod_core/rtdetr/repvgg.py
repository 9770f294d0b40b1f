"""Convolution + batch-norm units and the RepVGG block (Ding et al. 2021) with inference fusion.

Feature maps are ``(B, C, H, W)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ConvNormLayer", "RepVGGBlock", "activation_layer"]


def activation_layer(name: str | None) -> nn.Module:
    """``"relu" | "silu" | "gelu" | None`` -> the module (``None`` gives identity)."""
    table: dict[str | None, type[nn.Module]] = {
        "relu": nn.ReLU,
        "silu": nn.SiLU,
        "gelu": nn.GELU,
        None: nn.Identity,
    }
    if name not in table:
        raise ValueError(f"unknown activation {name!r}; known: relu, silu, gelu, None")
    return table[name]()


class ConvNormLayer(nn.Module):
    """``Conv2d(k, stride, padding=(k-1)//2, no bias) -> BatchNorm2d -> activation``."""

    def __init__(
        self,
        *,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        stride: int = 1,
        act: str | None = None,
    ) -> None:
        super().__init__()
        self.conv = nn.Conv2d(
            in_channels,
            out_channels,
            kernel_size,
            stride,
            padding=(kernel_size - 1) // 2,
            bias=False,
        )
        self.norm = nn.BatchNorm2d(out_channels)
        self.act = activation_layer(act)

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.norm(self.conv(x)))


def _fold_batch_norm(conv: nn.Conv2d, norm: nn.BatchNorm2d) -> tuple[Tensor, Tensor]:
    """Kernel and bias of the single conv equal to ``norm(conv(x))`` with running statistics."""
    std = (norm.running_var + norm.eps).sqrt()
    scale = norm.weight / std
    kernel = conv.weight * scale.reshape(-1, 1, 1, 1)
    bias = norm.bias - norm.running_mean * scale
    if conv.bias is not None:
        bias = bias + conv.bias * scale
    return kernel, bias


class RepVGGBlock(nn.Module):
    """``act(BN(conv3x3(x)) + BN(conv1x1(x)))``; :meth:`fuse` turns it into ``act(conv3x3(x))``.

    The fused form equals the training-time block when batch norm uses its running statistics
    (eval mode). After :meth:`fuse` the two branches are dropped and the block is inference-only.
    """

    def __init__(self, *, in_channels: int, out_channels: int, act: str | None = "relu") -> None:
        super().__init__()
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.conv1 = ConvNormLayer(
            in_channels=in_channels, out_channels=out_channels, kernel_size=3, act=None
        )
        self.conv2 = ConvNormLayer(
            in_channels=in_channels, out_channels=out_channels, kernel_size=1, act=None
        )
        self.act = activation_layer(act)
        self.fused: nn.Conv2d | None = None

    def forward(self, x: Tensor) -> Tensor:
        if self.fused is not None:
            return self.act(self.fused(x))
        return self.act(self.conv1(x) + self.conv2(x))

    @torch.no_grad()
    def equivalent_kernel_bias(self) -> tuple[Tensor, Tensor]:
        """The ``(out, in, 3, 3)`` kernel and ``(out,)`` bias of the fused 3×3 convolution."""
        k3, b3 = _fold_batch_norm(self.conv1.conv, self.conv1.norm)
        k1, b1 = _fold_batch_norm(self.conv2.conv, self.conv2.norm)
        return k3 + F.pad(k1, [1, 1, 1, 1]), b3 + b1

    @torch.no_grad()
    def fuse(self) -> None:
        """Replace both branches by one 3×3 convolution (inference only; idempotent)."""
        if self.fused is not None:
            return
        kernel, bias = self.equivalent_kernel_bias()
        conv = nn.Conv2d(self.in_channels, self.out_channels, 3, 1, padding=1, bias=True)
        conv = conv.to(device=kernel.device, dtype=kernel.dtype)
        conv.weight.copy_(kernel)
        conv.bias.copy_(bias)
        self.fused = conv
        del self.conv1
        del self.conv2
