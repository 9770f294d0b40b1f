"""Mixed precision: when the engine autocasts, and the parts of a model that stay float32.

The engine trains under ``torch.autocast`` on CUDA (``optimization.amp``, see
:func:`autocast_settings`: bfloat16 where the GPU supports it, else float16 with a gradient
scaler); evaluation and prediction always run in float32. Autocast runs convolutions, linear
layers and matrix products in the low-precision type; that is what it is for in the feature
extractors, and wrong for three other kinds of work, which this module's region keeps in
float32 (mmdetection's ``force_fp32`` and RT-DETR's criterion, run outside autocast, do the
same):

- **box decoding and geometry**: bfloat16 keeps 8 significant bits, so a LiDAR box centre at
  x = 40 m is rounded to a 0.25 m grid, and a projection through the calibration (a matrix
  product, which autocast would cast) to a grid of several pixels;
- **losses**: a sum over a feature map overflows float16 (65504) and loses digits in bfloat16;
- **matching and assignment**: IoU ties and Hungarian costs decide which query trains on
  which object.

Inside :func:`float32_region` autocast is off on every device where it was on; tensors made
by autocast outside must be cast on the way in (:func:`float32_tensors`). Without autocast
both are no-ops: float32 tensors are returned as they are, so a float32 run is unchanged bit
for bit.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import ExitStack, contextmanager
from typing import Any

import torch
from torch import Tensor

__all__ = [
    "as_float32",
    "autocast_settings",
    "float32_region",
    "float32_tensors",
    "load_scaler_state",
]

#: the device types whose autocast state the region switches off
AUTOCAST_DEVICE_TYPES: tuple[str, ...] = ("cuda", "cpu")

_LOW_PRECISION = (torch.float16, torch.bfloat16)


def autocast_settings(device: torch.device, *, enabled: bool) -> tuple[bool, torch.dtype]:
    """``(autocast on, its dtype)`` of a training step for ``optimization.amp = enabled`` on
    ``device``: on CUDA only (CPU autocast is slower than float32 on CPUs without bfloat16
    units); bfloat16 where the GPU has it (no gradient scaler needed), else float16, whose
    range needs one."""
    if not enabled or device.type != "cuda":
        return False, torch.float32
    # without including_emulation=False torch says yes on any GPU that can store bfloat16
    # (V100, T4), where bfloat16 arithmetic is emulated and slow
    native = torch.cuda.is_bf16_supported(including_emulation=False)
    return True, torch.bfloat16 if native else torch.float16


def load_scaler_state(scaler: torch.amp.GradScaler, state: Mapping[str, Any] | None) -> None:
    """Restore a gradient scaler from a checkpoint's ``scaler`` state when both sides use one.

    A run resumed with another precision than it was saved with (a float32 or bfloat16
    checkpoint on a float16 GPU, or the reverse) starts a fresh scale: ``GradScaler`` refuses
    the empty state a disabled scaler saves."""
    if state and scaler.is_enabled():
        scaler.load_state_dict(dict(state))


@contextmanager
def float32_region() -> Iterator[None]:
    """Switch autocast off (CUDA and CPU) for the body; restored on exit."""
    with ExitStack() as stack:
        for device_type in AUTOCAST_DEVICE_TYPES:
            if torch.is_autocast_enabled(device_type):
                stack.enter_context(torch.autocast(device_type, enabled=False))
        yield


def as_float32(tensor: Tensor) -> Tensor:
    """``tensor`` as float32 when it is float16 or bfloat16; any other tensor unchanged (the
    same object, so no copy and no change to a float32 run)."""
    return tensor.float() if tensor.dtype in _LOW_PRECISION else tensor


def float32_tensors(tensors: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """A copy of the mapping with each low-precision tensor cast by :func:`as_float32`."""
    return {key: as_float32(value) for key, value in tensors.items()}
