"""Convert sparse-conv weights between spconv's layouts and ours.

Ours is spconv 2.2+'s KRSC, ``(out_channels, *kernel_size, in_channels)``, so spconv 2.x
weights load unchanged. Older checkpoints (spconv 1.x, or 2.x with
``SPCONV_SAVED_WEIGHT_LAYOUT``) may hold RSKC ``(*kernel, out, in)`` or RSCK
``(*kernel, in, out)``; the kernel axes are always row-major ``[kD, kH, kW]``.
"""

from __future__ import annotations

import torch

LAYOUTS = ("KRSC", "RSKC", "RSCK")


class WeightLayoutError(ValueError):
    """Unknown layout name or a weight of the wrong rank."""


def _check(weight: torch.Tensor, layout: str) -> int:
    if layout not in LAYOUTS:
        raise WeightLayoutError(f"weight layout must be one of {list(LAYOUTS)}, got {layout!r}")
    if weight.dim() < 3:
        raise WeightLayoutError(
            f"sparse conv weight needs >= 3 dims (channels and kernel), got {tuple(weight.shape)}"
        )
    return weight.dim() - 2


def weight_from_spconv(weight: torch.Tensor, layout: str = "KRSC") -> torch.Tensor:
    """A spconv weight in ``layout`` → ours, ``(out, *kernel, in)``."""
    ndim = _check(weight, layout)
    kernel_axes = list(range(ndim))
    if layout == "KRSC":
        return weight.contiguous()
    if layout == "RSKC":  # (*kernel, out, in)
        return weight.permute(ndim, *kernel_axes, ndim + 1).contiguous()
    return weight.permute(ndim + 1, *kernel_axes, ndim).contiguous()  # RSCK: (*kernel, in, out)


def weight_to_spconv(weight: torch.Tensor, layout: str = "KRSC") -> torch.Tensor:
    """Ours ``(out, *kernel, in)`` → a spconv weight in ``layout``."""
    ndim = _check(weight, layout)
    kernel_axes = list(range(1, ndim + 1))
    if layout == "KRSC":
        return weight.contiguous()
    if layout == "RSKC":
        return weight.permute(*kernel_axes, 0, ndim + 1).contiguous()
    return weight.permute(*kernel_axes, ndim + 1, 0).contiguous()
