"""The mixed-precision part of a training step: autocast and the gradient scaler.

``optimization.amp`` turns it on for CUDA runs (:func:`cod_core.mixed_precision.autocast_settings`:
bfloat16 where the GPU has it natively, else float16, whose range needs a gradient scaler).
Off, every method is the plain float32 step: ``autocast()`` enters nothing and the disabled
scaler passes the loss and the optimizer step through unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import torch

from cod_core.mixed_precision import autocast_settings, load_scaler_state

__all__ = ["MixedPrecisionStep"]


class MixedPrecisionStep:
    """``with step.autocast(): loss = ...``, then ``backward(loss)``, ``unscale_(optimizer)``
    before clipping, ``step(optimizer)``; ``state_dict``/``load_state_dict`` for checkpoints.

    Args:
        device: the device the model trains on (its type is autocast's device type).
        enabled: ``optimization.amp``.
    """

    def __init__(self, *, device: torch.device, enabled: bool) -> None:
        self.enabled, self.dtype = autocast_settings(device, enabled=enabled)
        self.device_type = device.type
        self.scaler = torch.amp.GradScaler(
            device.type, enabled=self.enabled and self.dtype == torch.float16
        )

    def autocast(self) -> AbstractContextManager[Any]:
        """The forward's context: autocast to :attr:`dtype` when enabled."""
        if not self.enabled:
            return nullcontext()
        return torch.autocast(self.device_type, dtype=self.dtype)

    def backward(self, loss: torch.Tensor) -> None:
        """Backward of the (scaled, with float16) loss."""
        self.scaler.scale(loss).backward()

    def unscale_(self, optimizer: torch.optim.Optimizer) -> None:
        """Bring the gradients back to their true scale (before clipping them)."""
        self.scaler.unscale_(optimizer)

    def step(self, optimizer: torch.optim.Optimizer) -> None:
        """The optimizer step (skipped by the scaler when a float16 gradient overflowed)."""
        self.scaler.step(optimizer)
        self.scaler.update()

    def state_dict(self) -> dict[str, Any]:
        return self.scaler.state_dict()

    def load_state_dict(self, state: Mapping[str, Any] | None) -> None:
        """A checkpoint's scaler state (see :func:`~cod_core.mixed_precision.load_scaler_state`)."""
        load_scaler_state(self.scaler, state)
