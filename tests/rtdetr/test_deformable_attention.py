"""Multi-scale deformable attention core against a naive per-head, per-point bilinear loop."""

from __future__ import annotations

import math

import torch

from cod_core.rtdetr.deformable_attention import MSDeformableAttention, deformable_attention_core


def _bilinear_zero_padded(value: torch.Tensor, x: float, y: float) -> torch.Tensor:
    """``value (H, W, D)`` at normalized ``(x, y)``; pixel centres at ``(i + 0.5) / W``."""
    h, w, _ = value.shape
    px, py = x * w - 0.5, y * h - 0.5
    x0, y0 = math.floor(px), math.floor(py)
    out = torch.zeros(value.shape[-1], dtype=value.dtype)
    for dy in (0, 1):
        for dx in (0, 1):
            xi, yi = x0 + dx, y0 + dy
            wx = 1.0 - abs(px - xi)
            wy = 1.0 - abs(py - yi)
            if 0 <= xi < w and 0 <= yi < h:
                out += wx * wy * value[yi, xi]
    return out


def _naive(value, shapes, locations, weights):
    b, _, n_heads, head_dim = value.shape
    _, q, _, _, n_points, _ = locations.shape
    starts = [0]
    for h, w in shapes:
        starts.append(starts[-1] + h * w)
    out = torch.zeros(b, q, n_heads * head_dim, dtype=torch.float64)
    for bi in range(b):
        for qi in range(q):
            for hi in range(n_heads):
                acc = torch.zeros(head_dim, dtype=torch.float64)
                for li, (h, w) in enumerate(shapes):
                    level = value[bi, starts[li] : starts[li + 1], hi].reshape(h, w, head_dim)
                    for pi in range(n_points):
                        x, y = locations[bi, qi, hi, li, pi].tolist()
                        acc += weights[bi, qi, hi, li, pi] * _bilinear_zero_padded(level, x, y)
                out[bi, qi, hi * head_dim : (hi + 1) * head_dim] = acc
    return out


def test_core_matches_naive_loop_including_points_outside_the_map():
    g = torch.Generator().manual_seed(0)
    shapes = [(6, 9), (3, 5), (2, 3)]
    b, q, heads, head_dim, points = 2, 5, 8, 4, 4
    s = sum(h * w for h, w in shapes)
    value = torch.randn(b, s, heads, head_dim, generator=g, dtype=torch.float64)
    # locations in [-0.3, 1.3]: a good share fall outside the map or in the border half-pixel
    locations = torch.rand(b, q, heads, len(shapes), points, 2, generator=g, dtype=torch.float64)
    locations = locations * 1.6 - 0.3
    weights = torch.rand(b, q, heads, len(shapes), points, generator=g, dtype=torch.float64)
    weights = weights.flatten(-2).softmax(-1).reshape(weights.shape)
    outside = ((locations < 0) | (locations > 1)).any(-1)
    assert outside.float().mean() > 0.2  # the test really exercises out-of-map samples

    expected = _naive(value, shapes, locations, weights)
    got = deformable_attention_core(value.float(), shapes, locations.float(), weights.float())
    assert got.shape == (b, q, heads * head_dim)
    assert torch.allclose(got.double(), expected, atol=1e-5), (got.double() - expected).abs().max()


def test_fully_outside_points_read_zero():
    shapes = [(4, 4)]
    value = torch.randn(1, 16, 1, 2)
    locations = torch.full((1, 1, 1, 1, 1, 2), 1.5)
    weights = torch.ones(1, 1, 1, 1, 1)
    assert torch.all(deformable_attention_core(value, shapes, locations, weights) == 0)


def test_module_box_reference_shapes_and_initial_offsets():
    torch.manual_seed(0)
    attn = MSDeformableAttention(embed_dim=32, num_heads=8, num_levels=3, num_points=4)
    shapes = [(8, 8), (4, 4), (2, 2)]
    value = torch.randn(2, sum(h * w for h, w in shapes), 32)
    query = torch.randn(2, 7, 32)
    boxes = torch.rand(2, 7, 1, 4) * 0.5 + 0.25
    assert attn(query, boxes, value, shapes).shape == (2, 7, 32)
    points = torch.rand(2, 7, 3, 2)
    assert attn(query, points, value, shapes).shape == (2, 7, 32)
    # initial offsets: head directions on a ring, point k at distance k + 1 (max-norm)
    bias = attn.sampling_offsets.bias.reshape(8, 3, 4, 2)
    assert torch.allclose(bias[:, :, :, :].abs().amax(-1), torch.arange(1.0, 5.0).expand(8, 3, 4))
