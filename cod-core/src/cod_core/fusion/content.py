"""Content vectors of LiDAR queries: class embedding (+ score/box projection) (+ image memory).

The paper's content is a learned embedding of the detection's class. Two optional terms:
a learned projection of the detection's score and box geometry, and the image memory (the
RT-DETR encoder's maps) averaged over a grid of points inside the reference box. Both
optional terms start at zero (their last layer is zero-initialized), so an untrained model
starts from the paper's content.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cod_core.mixed_precision import as_float32

__all__ = ["GEOMETRY_FEATURES", "QueryContent", "geometry_features", "sample_memory"]

#: Width of :func:`geometry_features`.
GEOMETRY_FEATURES = 11
#: Range (metres) that scales the detection's distance in the geometry features.
RANGE_SCALE = 50.0


def geometry_features(scores: Tensor, boxes3d: Tensor, reference: Tensor) -> Tensor:
    """``(B, Q)``, ``(B, Q, 7)``, ``(B, Q, 4)`` → ``(B, Q, 11)``: score, reference cxcywh,
    log size, sin/cos yaw, BEV distance / 50 m."""
    size = boxes3d[..., 3:6].clamp(min=1e-2).log()
    yaw = boxes3d[..., 6]
    distance = boxes3d[..., :2].norm(dim=-1) / RANGE_SCALE
    return torch.cat(
        [
            scores[..., None],
            reference,
            size,
            yaw.sin()[..., None],
            yaw.cos()[..., None],
            distance[..., None],
        ],
        dim=-1,
    )


def sample_memory(feats: list[Tensor], reference: Tensor, points: int) -> Tensor:
    """Mean of the image maps over a ``points × points`` grid inside each reference box.

    ``feats``: levels ``(B, D, H_l, W_l)``; ``reference (B, Q, 4)`` normalized cxcywh.
    Returns ``(B, Q, D)``, bilinear samples averaged over the grid and the levels.
    """
    steps = (torch.arange(points, device=reference.device, dtype=reference.dtype) + 0.5) / points
    offsets = steps - 0.5
    oy, ox = torch.meshgrid(offsets, offsets, indexing="ij")
    grid_x = reference[..., 0:1] + ox.reshape(1, 1, -1) * reference[..., 2:3]
    grid_y = reference[..., 1:2] + oy.reshape(1, 1, -1) * reference[..., 3:4]
    grid = torch.stack([grid_x, grid_y], dim=-1) * 2.0 - 1.0  # (B, Q, P, 2) in [-1, 1]
    total = None
    for level in feats:
        # float32 under autocast: a bfloat16 grid would round the reference boxes' sampling
        # points to steps of 1/256 of the image
        values = as_float32(level)
        sampled = F.grid_sample(values, grid.to(values.dtype), align_corners=False)  # (B, D, Q, P)
        mean = sampled.mean(dim=-1).transpose(1, 2)  # (B, Q, D)
        total = mean if total is None else total + mean
    if total is None:
        raise ValueError("sample_memory needs at least one feature level")
    return total / len(feats)


class QueryContent(nn.Module):
    """``forward(labels (B, Q), scores (B, Q), boxes3d (B, Q, 7), reference (B, Q, 4),
    feats=None) -> (B, Q, D)`` content vectors.

    Args:
        num_classes: classes of the 3D detector (label ``i`` → embedding ``i``).
        hidden_dim: RT-DETR's decoder width ``D``.
        score_box: add the projection of :func:`geometry_features`.
        memory: add the projected :func:`sample_memory` (``feats`` then required).
        memory_points: sampling grid per side.
    """

    def __init__(
        self,
        *,
        num_classes: int,
        hidden_dim: int,
        score_box: bool = True,
        memory: bool = True,
        memory_points: int = 3,
    ) -> None:
        super().__init__()
        self.memory_points = int(memory_points)
        self.class_embed = nn.Embedding(num_classes, hidden_dim)
        self.geometry = (
            nn.Sequential(
                nn.Linear(GEOMETRY_FEATURES, hidden_dim),
                nn.ReLU(),
                nn.Linear(hidden_dim, hidden_dim),
            )
            if score_box
            else None
        )
        self.memory = nn.Linear(hidden_dim, hidden_dim) if memory else None
        for last in (
            None if self.geometry is None else self.geometry[-1],
            self.memory,
        ):
            if last is not None:
                nn.init.zeros_(last.weight)
                nn.init.zeros_(last.bias)

    def forward(
        self,
        labels: Tensor,
        scores: Tensor,
        boxes3d: Tensor,
        reference: Tensor,
        feats: list[Tensor] | None = None,
    ) -> Tensor:
        content = self.class_embed(labels.clamp(0, self.class_embed.num_embeddings - 1))
        if self.geometry is not None:
            content = content + self.geometry(geometry_features(scores, boxes3d, reference))
        if self.memory is not None:
            if feats is None:
                raise ValueError("QueryContent(memory=True) needs the image feature maps")
            content = content + self.memory(
                sample_memory(feats, reference.detach(), self.memory_points)
            )
        return content
