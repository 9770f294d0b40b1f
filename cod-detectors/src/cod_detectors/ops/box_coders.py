"""Residual box coder of anchor-based detectors (SECOND / PointPillars) and direction helpers.

Boxes and anchors are ``(..., 7)`` ``(x, y, z, dx, dy, dz, yaw)`` in the LiDAR frame. With the
anchor diagonal ``d = sqrt(dxa² + dya²)`` the residual of box ``g`` against anchor ``a`` is

    ((xg - xa) / d, (yg - ya) / d, (zg - za) / dza,
     log(dxg / dxa), log(dyg / dya), log(dzg / dza), yawg - yawa)

The angle residual is learned through :func:`cod_detectors.ops.losses.add_sin_difference`
(``sin(Δ)``, blind to a flip by π); a direction classifier with ``num_bins`` bins over
``[dir_offset, dir_offset + 2π)`` tells the two headings apart.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "ResidualCoder",
    "apply_direction",
    "direction_targets",
    "limit_period",
]


def limit_period(value: torch.Tensor, offset: float = 0.5, period: float = math.pi) -> torch.Tensor:
    """``value`` shifted by whole periods into ``[-offset * period, (1 - offset) * period)``."""
    return value - torch.floor(value / period + offset) * period


class ResidualCoder:
    """Encode boxes as residuals against anchors and back (see the module docstring)."""

    code_size = 7

    def encode(self, boxes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
        """(..., 7) target boxes and (..., 7) anchors → (..., 7) residuals."""
        xa, ya, za, dxa, dya, dza, ra = torch.unbind(anchors[..., :7], dim=-1)
        xg, yg, zg, dxg, dyg, dzg, rg = torch.unbind(boxes[..., :7], dim=-1)
        dxa, dya, dza = dxa.clamp(min=1e-5), dya.clamp(min=1e-5), dza.clamp(min=1e-5)
        dxg, dyg, dzg = dxg.clamp(min=1e-5), dyg.clamp(min=1e-5), dzg.clamp(min=1e-5)
        diagonal = torch.sqrt(dxa**2 + dya**2)
        return torch.stack(
            [
                (xg - xa) / diagonal,
                (yg - ya) / diagonal,
                (zg - za) / dza,
                torch.log(dxg / dxa),
                torch.log(dyg / dya),
                torch.log(dzg / dza),
                rg - ra,
            ],
            dim=-1,
        )

    def decode(self, deltas: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
        """(..., 7) residuals and (..., 7) anchors → (..., 7) boxes."""
        xa, ya, za, dxa, dya, dza, ra = torch.unbind(anchors[..., :7], dim=-1)
        xt, yt, zt, dxt, dyt, dzt, rt = torch.unbind(deltas[..., :7], dim=-1)
        diagonal = torch.sqrt(dxa**2 + dya**2)
        return torch.stack(
            [
                xt * diagonal + xa,
                yt * diagonal + ya,
                zt * dza + za,
                torch.exp(dxt) * dxa,
                torch.exp(dyt) * dya,
                torch.exp(dzt) * dza,
                rt + ra,
            ],
            dim=-1,
        )


def direction_targets(
    anchors: torch.Tensor, residuals: torch.Tensor, *, dir_offset: float, num_bins: int = 2
) -> torch.Tensor:
    """Direction bin (..., ) int64 of the target heading ``anchor yaw + residual yaw``.

    Bin ``k`` covers ``[dir_offset + k * 2π / num_bins, dir_offset + (k + 1) * 2π / num_bins)``.
    """
    yaw = residuals[..., 6] + anchors[..., 6]
    offset = limit_period(yaw - dir_offset, 0.0, 2 * math.pi)
    bins = torch.floor(offset / (2 * math.pi / num_bins)).long()
    return bins.clamp(0, num_bins - 1)


def apply_direction(
    yaw: torch.Tensor,
    dir_labels: torch.Tensor,
    *,
    dir_offset: float,
    dir_limit_offset: float = 0.0,
    num_bins: int = 2,
) -> torch.Tensor:
    """The heading of decoded ``yaw`` (...) moved into the predicted direction bin (...).

    Returned in ``[-π, π)``, the same range as the centre-based detectors' headings, so every
    detector hands the image branch uniformly wrapped yaws.
    """
    period = 2 * math.pi / num_bins
    rot = limit_period(yaw - dir_offset, dir_limit_offset, period)
    heading = rot + dir_offset + period * dir_labels.to(yaw.dtype)
    return limit_period(heading, 0.5, 2 * math.pi)
