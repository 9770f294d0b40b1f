"""AdamW with parameter groups and the learning-rate schedule of a run.

Groups: weight decay only on weight matrices and kernels (not on norms, biases, embeddings or
any parameter of one dimension or less); the image backbone's parameters (RT-DETR's PResNet)
get ``lr * backbone_lr_mult``. Schedule: linear warm-up over ``warmup_steps`` from
``warmup_start_factor * lr``, then ``onecycle`` (cosine rise to ``lr`` over the first 30 % of the
rest from ``lr / 10``, then cosine fall to ``min_lr_factor * lr``, as OpenPCDet's adam_onecycle),
``cosine`` (cosine fall to ``min_lr_factor * lr``) or ``constant``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

__all__ = ["LearningRateFactor", "build_optimizer", "build_scheduler", "parameter_groups"]

_NO_DECAY_MODULES = (
    nn.modules.batchnorm._NormBase,
    nn.LayerNorm,
    nn.GroupNorm,
    nn.Embedding,
)
ONECYCLE_RISE = 0.3
ONECYCLE_DIV = 10.0


def _backbone_parameter_ids(model: nn.Module) -> set[int]:
    from cod_core.rtdetr.backbone import PResNet

    return {id(p) for m in model.modules() if isinstance(m, PResNet) for p in m.parameters()}


def parameter_groups(
    model: nn.Module, *, lr: float, weight_decay: float, backbone_lr_mult: float
) -> list[dict[str, Any]]:
    """Up to four AdamW groups: (backbone or not) x (decay or not); empty groups left out."""
    no_decay: set[int] = set()
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if isinstance(module, _NO_DECAY_MODULES) or p.ndim <= 1 or name.endswith("bias"):
                no_decay.add(id(p))
    backbone = _backbone_parameter_ids(model)
    groups: dict[tuple[bool, bool], list[nn.Parameter]] = {}
    for p in model.parameters():
        if p.requires_grad:
            groups.setdefault((id(p) in backbone, id(p) not in no_decay), []).append(p)
    out = []
    for (is_backbone, decay), params in sorted(groups.items()):
        out.append(
            {
                "params": params,
                "lr": lr * (backbone_lr_mult if is_backbone else 1.0),
                "weight_decay": weight_decay if decay else 0.0,
                "name": f"{'backbone' if is_backbone else 'model'}/{'decay' if decay else 'no_decay'}",
            }
        )
    return out


def build_optimizer(model: nn.Module, optimization: Mapping[str, Any]) -> torch.optim.AdamW:
    """AdamW over :func:`parameter_groups` of ``model``."""
    groups = parameter_groups(
        model,
        lr=optimization["lr"],
        weight_decay=optimization["weight_decay"],
        backbone_lr_mult=optimization["backbone_lr_mult"],
    )
    if not groups:
        from cod_core.engine.config import ConfigError

        raise ConfigError(f"the model ({type(model).__name__}) has no trainable parameters")
    # foreach: the multi-tensor update (about half the time of the per-tensor loop on a CPU)
    return torch.optim.AdamW(groups, lr=optimization["lr"], betas=(0.9, 0.99), foreach=True)


class LearningRateFactor:
    """The factor on each group's base learning rate at step ``s`` (a picklable callable)."""

    def __init__(
        self,
        *,
        total_steps: int,
        schedule: str,
        warmup_steps: int = 0,
        warmup_start_factor: float = 0.1,
        min_lr_factor: float = 0.01,
    ) -> None:
        self.total_steps = max(1, int(total_steps))
        self.schedule = schedule
        self.warmup_steps = min(int(warmup_steps), self.total_steps - 1)
        self.warmup_start_factor = float(warmup_start_factor)
        self.min_lr_factor = float(min_lr_factor)

    def __call__(self, step: int) -> float:
        if step < self.warmup_steps:
            start = self.warmup_start_factor
            return start + (1.0 - start) * step / self.warmup_steps
        rest = max(1, self.total_steps - self.warmup_steps)
        p = min(1.0, (step - self.warmup_steps) / rest)
        low = self.min_lr_factor
        if self.schedule == "constant":
            return 1.0
        if self.schedule == "cosine":
            return low + (1.0 - low) * 0.5 * (1.0 + math.cos(math.pi * p))
        if p < ONECYCLE_RISE:
            start = 1.0 / ONECYCLE_DIV
            return start + (1.0 - start) * 0.5 * (1.0 - math.cos(math.pi * p / ONECYCLE_RISE))
        q = (p - ONECYCLE_RISE) / (1.0 - ONECYCLE_RISE)
        return low + (1.0 - low) * 0.5 * (1.0 + math.cos(math.pi * q))


def build_scheduler(
    optimizer: torch.optim.Optimizer, optimization: Mapping[str, Any], *, total_steps: int
) -> torch.optim.lr_scheduler.LambdaLR:
    """A per-step LambdaLR with :class:`LearningRateFactor`."""
    factor = LearningRateFactor(
        total_steps=total_steps,
        schedule=optimization["schedule"],
        warmup_steps=optimization["warmup_steps"],
        warmup_start_factor=optimization["warmup_start_factor"],
        min_lr_factor=optimization["min_lr_factor"],
    )
    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def schedule_end_note(
    scheduler: torch.optim.lr_scheduler.LambdaLR, total_steps: int, *, step: int
) -> str | None:
    """A warning when a resumed schedule (restored with its own length) was planned for
    another length than this run's ``total_steps``: after its end the steps keep its last
    learning rate; before its end the run stops without having annealed."""
    factor = scheduler.lr_lambdas[0]
    if not isinstance(factor, LearningRateFactor) or factor.schedule == "constant":
        return None
    if step >= total_steps:  # nothing left to train
        return None
    planned = f"the resumed {factor.schedule} schedule was planned for {factor.total_steps} steps"
    if factor.total_steps < total_steps:
        after = factor.total_steps + 1
        steps = f"step {after}" if after == total_steps else f"steps {after}-{total_steps}"
        return (
            f"{planned}; {steps} keep{'s' if after == total_steps else ''} its last learning "
            f"rate ({factor(factor.total_steps):g} x lr)"
        )
    if factor.total_steps > total_steps:
        return (
            f"{planned}; the run stops at step {total_steps}, at {factor(total_steps):g} x lr "
            f"instead of its last {factor(factor.total_steps):g} x lr"
        )
    return None


def clip_gradients(model: nn.Module, max_norm: float) -> None:
    """Clip the gradient norm to ``max_norm``, separately per branch of a model that names its
    branches (``model.gradient_branches() -> {name: parameters}``, as the consistency detector
    does: the 3D detector, and the image branch), else over all parameters.

    Per branch, so that joint training clips each branch as it would be clipped when trained
    alone: one global norm let the image branch's gradients (norm 25-100 late in a ``tiny``
    COD training, against 5-8 for the 3D detector's) scale the 3D detector's steps down by a
    factor that changed from step to step with the image loss. Measured on synthetic data of
    another seed than the benchmark reports (``cod run --detector pillarnet --data-seed 1``):
    with one global norm COD's 3D branch trained to twice the heatmap loss of the detector
    trained alone (last 300 steps 0.216 vs 0.088) and found fewer objects at 3D IoU 0.5 (Car /
    Ped. / Cyc. 71 / 51 / 11 against 71 / 47 / 18 alone); per branch 76 / 63 / 16, and the 3D
    mAP (moderate, loose) rose from 59.4 to 69.4 (alone 66.6).
    """
    branches = getattr(model, "gradient_branches", None)
    groups = branches() if callable(branches) else {"all": list(model.parameters())}
    for parameters in groups.values():
        parameters = [p for p in parameters if p.grad is not None]
        if parameters:
            torch.nn.utils.clip_grad_norm_(parameters, max_norm)
