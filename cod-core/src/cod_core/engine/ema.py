"""Exponential moving average of a model's weights (evaluated instead of the model when on)."""

from __future__ import annotations

import copy
from typing import Any

import torch
from torch import nn

__all__ = ["ModelEMA"]


class ModelEMA:
    """``shadow = d * shadow + (1 - d) * weights`` after every step, with the decay ramped up
    as ``d = min(decay, (1 + n) / (10 + n))`` over the first updates; buffers (BatchNorm
    statistics) are copied. ``module`` is the averaged model, in eval mode."""

    def __init__(self, model: nn.Module, *, decay: float) -> None:
        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay = float(decay)
        self.updates = 0

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))
        source = model.state_dict()
        averaged = {name for name, _ in self.module.named_parameters()}
        for name, shadow in self.module.state_dict().items():
            value = source[name].detach()
            if name in averaged and shadow.dtype.is_floating_point:
                shadow.mul_(d).add_(value.to(shadow.dtype), alpha=1.0 - d)
            else:
                shadow.copy_(value)

    def state_dict(self) -> dict[str, Any]:
        return {"module": self.module.state_dict(), "updates": self.updates, "decay": self.decay}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.module.load_state_dict(state["module"])
        self.updates = int(state["updates"])
        self.decay = float(state["decay"])
