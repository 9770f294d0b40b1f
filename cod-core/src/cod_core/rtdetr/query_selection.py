"""RT-DETR's top-k query selection from the encoder memory.

Every cell of every level is an anchor box centred on the cell, ``(x + 0.5) / W,
(y + 0.5) / H``, with side ``grid_size · 2^level`` (normalized); an anchor is valid only if
all four numbers lie strictly inside ``(eps, 1 - eps)``; invalid anchors are left out of the
top-k (or, with ``topk_invalid_anchors`` as upstream RT-DETR, keep a ``+inf`` box logit and
compete on their class score like the rest). The memory goes through the encoder
output head (linear + layer norm); a class head scores each cell and a 3-layer box MLP
refines its anchor (in logit space). The ``num_queries`` cells with the best class logit
become the decoder's queries: their (detached) features are the content, their (detached)
refined boxes the initial references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from cod_core.mixed_precision import as_float32

from .mlp import MLP

__all__ = ["QuerySelection", "SelectedQueries", "generate_anchors", "prior_prob_bias"]


def prior_prob_bias(prior_prob: float = 0.01) -> float:
    """Logit bias that makes the initial sigmoid score ``prior_prob``."""
    return -math.log((1.0 - prior_prob) / prior_prob)


def generate_anchors(
    spatial_shapes: list[tuple[int, int]],
    *,
    grid_size: float = 0.05,
    eps: float = 0.01,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
    invalid_logit: float = 0.0,
) -> tuple[Tensor, Tensor]:
    """Anchor logits ``(1, S, 4)`` (inverse sigmoid of cxcywh; ``invalid_logit`` where invalid:
    0, or upstream RT-DETR's ``inf``) and the valid mask ``(1, S, 1)``, levels concatenated in
    row-major order."""
    anchors = []
    for level, (h, w) in enumerate(spatial_shapes):
        ys, xs = torch.meshgrid(
            torch.arange(h, dtype=dtype, device=device),
            torch.arange(w, dtype=dtype, device=device),
            indexing="ij",
        )
        centres = torch.stack([(xs + 0.5) / w, (ys + 0.5) / h], dim=-1).reshape(-1, 2)
        sizes = torch.full_like(centres, grid_size * (2.0**level))
        anchors.append(torch.cat([centres, sizes], dim=-1))
    boxes = torch.cat(anchors, dim=0)[None]
    valid = ((boxes > eps) & (boxes < 1.0 - eps)).all(-1, keepdim=True)
    logits = torch.log(boxes / (1.0 - boxes))
    return torch.where(valid, logits, torch.full_like(logits, invalid_logit)), valid


@dataclass(kw_only=True)
class SelectedQueries:
    """``content (B, K, D)`` and ``reference_logits (B, K, 4)``, both detached; the encoder
    predictions of the chosen cells ``logits (B, K, C)``, ``boxes (B, K, 4)`` (sigmoid,
    with gradient) and their flat memory indices ``index (B, K)``."""

    content: Tensor
    reference_logits: Tensor
    logits: Tensor
    boxes: Tensor
    index: Tensor


class QuerySelection(nn.Module):
    """Encoder output head + top-k selection; ``forward(memory (B, S, D), spatial_shapes)``.

    ``topk_invalid_anchors``: upstream RT-DETR's selection (invalid anchors get a ``+inf`` box
    logit and are not masked out of the top-k), for its weights; default False (masked).
    """

    def __init__(
        self,
        *,
        hidden_dim: int,
        num_classes: int,
        num_queries: int,
        grid_size: float = 0.05,
        eps: float = 0.01,
        topk_invalid_anchors: bool = False,
    ) -> None:
        super().__init__()
        self.num_queries = num_queries
        self.grid_size = grid_size
        self.eps = eps
        self.topk_invalid_anchors = bool(topk_invalid_anchors)
        self.enc_output = nn.Sequential(nn.Linear(hidden_dim, hidden_dim), nn.LayerNorm(hidden_dim))
        self.enc_score_head = nn.Linear(hidden_dim, num_classes)
        self.enc_bbox_head = MLP(
            input_dim=hidden_dim, hidden_dim=hidden_dim, output_dim=4, num_layers=3
        )
        self._anchor_cache: dict[tuple, tuple[Tensor, Tensor, int]] = {}
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        nn.init.constant_(self.enc_score_head.bias, prior_prob_bias(0.01))
        nn.init.zeros_(self.enc_bbox_head.layers[-1].weight)
        nn.init.zeros_(self.enc_bbox_head.layers[-1].bias)
        nn.init.xavier_uniform_(self.enc_output[0].weight)

    def anchors(
        self, spatial_shapes: list[tuple[int, int]], memory: Tensor
    ) -> tuple[Tensor, Tensor, int]:
        """Cached ``(anchor_logits (1, S, 4), valid (1, S, 1), number of valid anchors)``."""
        key = (tuple(spatial_shapes), str(memory.device), memory.dtype, self.topk_invalid_anchors)
        if key not in self._anchor_cache:
            logits, valid = generate_anchors(
                spatial_shapes,
                grid_size=self.grid_size,
                eps=self.eps,
                device=memory.device,
                dtype=torch.promote_types(memory.dtype, torch.float32),
                invalid_logit=float("inf") if self.topk_invalid_anchors else 0.0,
            )
            self._anchor_cache[key] = (logits, valid, int(valid.sum()))
        return self._anchor_cache[key]

    def forward(self, memory: Tensor, spatial_shapes: list[tuple[int, int]]) -> SelectedQueries:
        s = memory.shape[1]
        if self.num_queries > s:
            raise ValueError(
                f"num_queries={self.num_queries} exceeds the {s} cells of the feature maps "
                f"{spatial_shapes}; use a larger input or fewer queries"
            )
        anchor_logits, valid, num_valid = self.anchors(spatial_shapes, memory)
        if num_valid < self.num_queries and not self.topk_invalid_anchors:
            raise ValueError(
                f"only {num_valid} anchors of {spatial_shapes} lie inside ({self.eps}, "
                f"{1 - self.eps}); need num_queries={self.num_queries}"
            )
        features = self.enc_output(memory * valid.to(memory.dtype))
        # the heads' outputs in float32 under autocast (boxes and scores, not features)
        class_logits = as_float32(self.enc_score_head(features))
        box_logits = as_float32(self.enc_bbox_head(features)) + anchor_logits
        ranking = class_logits.max(-1).values
        if not self.topk_invalid_anchors:  # invalid anchors can never be chosen
            ranking = ranking.masked_fill(~valid[..., 0], float("-inf"))
        index = ranking.topk(self.num_queries, dim=1).indices

        def take(x: Tensor) -> Tensor:
            return x.gather(1, index.unsqueeze(-1).expand(-1, -1, x.shape[-1]))

        chosen_box_logits = take(box_logits)
        return SelectedQueries(
            content=take(features).detach(),
            reference_logits=chosen_box_logits.detach(),
            logits=take(class_logits),
            boxes=chosen_box_logits.sigmoid(),
            index=index,
        )
