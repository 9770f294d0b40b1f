"""Detection losses (element-wise, weighted; the caller sums and normalizes).

- :func:`sigmoid_focal_loss`: RetinaNet focal loss on logits, for anchor classification.
- :func:`weighted_smooth_l1_loss`: smooth-L1 with per-code weights, for box residuals.
- :func:`weighted_l1_loss`: L1 with per-code weights (centre-based regression).
- :func:`weighted_cross_entropy_loss`: softmax cross entropy, for the direction classifier.
- :func:`gaussian_focal_loss`: CornerNet/CenterNet focal loss on Gaussian heatmaps.
- :func:`add_sin_difference`: SECOND's sine-difference encoding of the angle residual.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

__all__ = [
    "add_sin_difference",
    "gaussian_focal_loss",
    "sigmoid_focal_loss",
    "weighted_cross_entropy_loss",
    "weighted_l1_loss",
    "weighted_smooth_l1_loss",
]


def sigmoid_focal_loss(
    logits: torch.Tensor,
    targets: torch.Tensor,
    weights: torch.Tensor | None = None,
    *,
    alpha: float = 0.25,
    gamma: float = 2.0,
) -> torch.Tensor:
    """Focal loss per element.

    Args:
        logits: (..., C) raw scores.
        targets: (..., C) one-hot (or soft) targets in [0, 1].
        weights: (...) per-anchor weights, broadcast over C; None = 1.

    Returns:
        (..., C) ``alpha_t (1 - p_t)^gamma BCE``.
    """
    prob = torch.sigmoid(logits)
    alpha_t = targets * alpha + (1.0 - targets) * (1.0 - alpha)
    one_minus_pt = targets * (1.0 - prob) + (1.0 - targets) * prob
    bce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    loss = alpha_t * one_minus_pt.pow(gamma) * bce
    return loss if weights is None else loss * weights.unsqueeze(-1)


def _code_weighted(diff: torch.Tensor, code_weights: Sequence[float] | None) -> torch.Tensor:
    if code_weights is None:
        return diff
    return diff * diff.new_tensor(list(code_weights))


def weighted_smooth_l1_loss(
    preds: torch.Tensor,
    targets: torch.Tensor,
    weights: torch.Tensor | None = None,
    *,
    beta: float = 1.0 / 9.0,
    code_weights: Sequence[float] | None = None,
) -> torch.Tensor:
    """Smooth-L1 per element: (..., D) preds and targets, (...) weights → (..., D).

    Targets that are NaN count as equal to the prediction (no loss).
    """
    targets = torch.where(torch.isnan(targets), preds.detach(), targets)
    diff = _code_weighted(preds - targets, code_weights).abs()
    if beta < 1e-5:
        loss = diff
    else:
        loss = torch.where(diff < beta, 0.5 * diff.pow(2) / beta, diff - 0.5 * beta)
    return loss if weights is None else loss * weights.unsqueeze(-1)


def weighted_l1_loss(
    preds: torch.Tensor,
    targets: torch.Tensor,
    weights: torch.Tensor | None = None,
    *,
    code_weights: Sequence[float] | None = None,
) -> torch.Tensor:
    """L1 per element: (..., D) preds and targets, (...) weights → (..., D)."""
    targets = torch.where(torch.isnan(targets), preds.detach(), targets)
    loss = _code_weighted(preds - targets, code_weights).abs()
    return loss if weights is None else loss * weights.unsqueeze(-1)


def weighted_cross_entropy_loss(
    logits: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Softmax cross entropy per anchor.

    Args:
        logits: (..., C); targets: (...) int64 class indices or (..., C) one-hot;
        weights: (...) or None.

    Returns:
        (...) losses.
    """
    if targets.dim() == logits.dim():
        targets = targets.argmax(dim=-1)
    loss = F.cross_entropy(
        logits.reshape(-1, logits.shape[-1]), targets.reshape(-1), reduction="none"
    )
    loss = loss.reshape(targets.shape)
    return loss if weights is None else loss * weights


def gaussian_focal_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    alpha: float = 2.0,
    beta: float = 4.0,
    eps: float = 1e-4,
) -> torch.Tensor:
    """CenterNet focal loss on probabilities, summed, divided by the number of peaks (≥ 1).

    Args:
        pred: (...) heatmap probabilities (after sigmoid); clamped to ``[eps, 1 - eps]``.
        target: (...) Gaussian heatmap in [0, 1], exactly 1 at object centres.
    """
    pred = pred.clamp(eps, 1.0 - eps)
    pos = target.eq(1).to(pred.dtype)
    neg = 1.0 - pos
    pos_loss = torch.log(pred) * (1.0 - pred).pow(alpha) * pos
    neg_loss = torch.log(1.0 - pred) * pred.pow(alpha) * (1.0 - target).pow(beta) * neg
    num_pos = pos.sum().clamp(min=1.0)
    return -(pos_loss.sum() + neg_loss.sum()) / num_pos


def add_sin_difference(
    preds: torch.Tensor, targets: torch.Tensor, dim: int = 6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Replace the angle column ``dim`` by ``sin(a) cos(b)`` and ``cos(a) sin(b)``.

    Their difference is ``sin(a - b)``, so a smooth-L1 on them penalizes the angle error
    while treating headings ``π`` apart as equal (the direction classifier resolves them).
    """
    a, b = preds[..., dim : dim + 1], targets[..., dim : dim + 1]
    pred_enc = torch.sin(a) * torch.cos(b)
    target_enc = torch.cos(a) * torch.sin(b)
    preds = torch.cat([preds[..., :dim], pred_enc, preds[..., dim + 1 :]], dim=-1)
    targets = torch.cat([targets[..., :dim], target_enc, targets[..., dim + 1 :]], dim=-1)
    return preds, targets
