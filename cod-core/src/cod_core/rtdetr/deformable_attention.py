"""Multi-scale deformable attention (Zhu et al., Deformable DETR), pure torch via grid_sample.

Coordinates: sampling locations are normalized image coordinates ``(x, y)`` in ``[0, 1]``,
``(0, 0)`` the top-left corner of the top-left pixel and ``(1, 1)`` the bottom-right corner of
the bottom-right pixel (``align_corners=False`` convention); a pixel centre of a level with
width ``W`` sits at ``(i + 0.5) / W``. Samples outside the map read zeros (bilinear
interpolation with zero padding).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cod_core.mixed_precision import as_float32

__all__ = ["MSDeformableAttention", "deformable_attention_core"]


def deformable_attention_core(
    value: Tensor,
    spatial_shapes: list[tuple[int, int]],
    sampling_locations: Tensor,
    attention_weights: Tensor,
) -> Tensor:
    """The attention sum, without projections.

    Args:
        value: ``(B, S, n_heads, head_dim)``, the levels' maps flattened row-major and
            concatenated, ``S = Σ H_l W_l``.
        spatial_shapes: ``[(H_l, W_l)]`` per level.
        sampling_locations: ``(B, Q, n_heads, n_levels, n_points, 2)``, normalized ``(x, y)``.
        attention_weights: ``(B, Q, n_heads, n_levels, n_points)``.

    Returns:
        ``(B, Q, n_heads * head_dim)``: per head ``Σ_l Σ_p w · bilinear(value_l, loc)``.
    """
    b, s, n_heads, head_dim = value.shape
    _, q, _, n_levels, n_points, _ = sampling_locations.shape
    if sum(h * w for h, w in spatial_shapes) != s:
        raise ValueError(f"spatial_shapes {spatial_shapes} do not add up to value length {s}")
    per_level = value.split([h * w for h, w in spatial_shapes], dim=1)
    grids = 2.0 * sampling_locations - 1.0
    sampled = []
    for level, (h, w) in enumerate(spatial_shapes):
        # (B, HW, heads, Dh) -> (B*heads, Dh, H, W)
        v = per_level[level].flatten(2).transpose(1, 2).reshape(b * n_heads, head_dim, h, w)
        # (B, Q, heads, P, 2) -> (B*heads, Q, P, 2)
        g = grids[:, :, :, level].transpose(1, 2).flatten(0, 1)
        # float32 under autocast (sampling points near 1 would round to steps of 1/256 in
        # bfloat16); it copies each level's values to float32, a no-op in a float32 run
        sampled.append(
            F.grid_sample(
                as_float32(v),
                as_float32(g),
                mode="bilinear",
                padding_mode="zeros",
                align_corners=False,
            )
        )  # (B*heads, Dh, Q, P)
    # (B*heads, Dh, Q, L*P) weighted by (B*heads, 1, Q, L*P)
    stacked = torch.stack(sampled, dim=-2).flatten(-2)
    weights = attention_weights.transpose(1, 2).reshape(b * n_heads, 1, q, n_levels * n_points)
    out = (stacked * weights).sum(-1).reshape(b, n_heads * head_dim, q)
    return out.transpose(1, 2).contiguous()


class MSDeformableAttention(nn.Module):
    """Deformable cross-attention of queries into a multi-scale memory.

    Each of ``num_heads`` heads samples ``num_points`` locations per level around the query's
    reference box: ``loc = centre + offset / num_points * size / 2`` (boxes as normalized
    ``cxcywh``) or ``loc = point + offset / (W_l, H_l)`` (points as normalized ``xy``), and
    sums them with softmax weights over all levels × points.

    ``forward(query (B, Q, D), reference (B, Q, 1 or n_levels, 4 or 2), value (B, S, D),
    spatial_shapes, value_mask (B, S) bool True=valid | None) -> (B, Q, D)``.
    """

    def __init__(
        self, *, embed_dim: int = 256, num_heads: int = 8, num_levels: int = 3, num_points: int = 4
    ) -> None:
        super().__init__()
        if embed_dim % num_heads != 0:
            raise ValueError(f"embed_dim {embed_dim} must be divisible by num_heads {num_heads}")
        self.embed_dim = embed_dim
        self.num_heads = num_heads
        self.num_levels = num_levels
        self.num_points = num_points
        self.head_dim = embed_dim // num_heads
        total = num_heads * num_levels * num_points
        self.sampling_offsets = nn.Linear(embed_dim, total * 2)
        self.attention_weights = nn.Linear(embed_dim, total)
        self.value_proj = nn.Linear(embed_dim, embed_dim)
        self.output_proj = nn.Linear(embed_dim, embed_dim)
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """Offsets start on a ring of head directions, point ``k`` at distance ``k + 1``."""
        nn.init.zeros_(self.sampling_offsets.weight)
        thetas = torch.arange(self.num_heads, dtype=torch.float32) * (
            2.0 * math.pi / self.num_heads
        )
        grid = torch.stack([thetas.cos(), thetas.sin()], -1)
        grid = grid / grid.abs().max(-1, keepdim=True).values
        grid = grid.reshape(self.num_heads, 1, 1, 2).repeat(1, self.num_levels, self.num_points, 1)
        grid *= torch.arange(1, self.num_points + 1, dtype=torch.float32).reshape(1, 1, -1, 1)
        self.sampling_offsets.bias.copy_(grid.flatten())
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        nn.init.xavier_uniform_(self.value_proj.weight)
        nn.init.zeros_(self.value_proj.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    def forward(
        self,
        query: Tensor,
        reference: Tensor,
        value: Tensor,
        spatial_shapes: list[tuple[int, int]],
        value_mask: Tensor | None = None,
    ) -> Tensor:
        b, q, _ = query.shape
        s = value.shape[1]
        value = self.value_proj(value)
        if value_mask is not None:
            value = value * value_mask.to(value.dtype).unsqueeze(-1)
        value = value.reshape(b, s, self.num_heads, self.head_dim)
        shape = (b, q, self.num_heads, self.num_levels, self.num_points)
        offsets = self.sampling_offsets(query).reshape(*shape, 2)
        weights = self.attention_weights(query).reshape(b, q, self.num_heads, -1)
        weights = weights.softmax(-1).reshape(shape)
        if reference.shape[-1] == 4:
            ref = reference[:, :, None, :, None]  # (B, Q, 1, L|1, 1, 4)
            locations = ref[..., :2] + offsets / self.num_points * ref[..., 2:] * 0.5
        elif reference.shape[-1] == 2:
            normalizer = torch.tensor(
                [[w, h] for h, w in spatial_shapes], dtype=query.dtype, device=query.device
            ).reshape(1, 1, 1, self.num_levels, 1, 2)
            locations = reference[:, :, None, :, None] + offsets / normalizer
        else:
            raise ValueError(f"reference last dim must be 2 or 4, got {reference.shape[-1]}")
        out = deformable_attention_core(value, spatial_shapes, locations, weights)
        return self.output_proj(out)
