"""Overlaps of LiDAR-frame boxes in torch: rotated bird's-eye-view IoU, 3D IoU, nearest-BEV IoU.

Boxes are ``(x, y, z, dx, dy, dz, yaw)`` in the LiDAR frame (x forward, y left, z up; ``z`` the
box centre; ``yaw`` counter-clockwise about +z from +x). The bird's-eye view is the x-y plane.

The rotated BEV intersection is the exact area of the intersection of two rectangles: the
vertices of the (convex) intersection polygon are the corners of each rectangle inside the
other and the crossings of their edges; they are ordered by angle about their centroid and the
area follows from the shoelace formula. Everything runs in float64 on whole batches of pairs;
pairs whose circumscribed circles do not meet are skipped (their overlap is 0). Results are
returned in the input dtype and carry no gradient.

The nearest-BEV IoU (anchor assignment) snaps each box to the axes and uses
:func:`cod_core.geometry.aligned_iou.box_iou`.
"""

from __future__ import annotations

import torch

from cod_core.geometry.aligned_iou import box_iou

__all__ = [
    "BoxShapeError",
    "bev_corners",
    "boxes_bev_intersection_paired",
    "boxes_bev_iou",
    "boxes_iou3d",
    "boxes_nearest_bev",
    "boxes_nearest_bev_iou",
    "candidate_pairs",
]

_CHUNK_PAIRS = 262_144
_SIGNS = ((0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5))  # counter-clockwise


class BoxShapeError(ValueError):
    """Boxes that are not an (N, 7) float tensor."""


def _check(boxes: torch.Tensor, name: str) -> torch.Tensor:
    if not isinstance(boxes, torch.Tensor) or boxes.dim() != 2 or boxes.shape[1] < 7:
        shape = tuple(boxes.shape) if isinstance(boxes, torch.Tensor) else type(boxes).__name__
        raise BoxShapeError(f"{name}: boxes must be an (N, 7) tensor, got {shape}")
    return boxes[:, :7].detach().to(torch.float64)


def bev_corners(boxes: torch.Tensor) -> torch.Tensor:
    """(N, ≥7) LiDAR boxes → (N, 4, 2) BEV corners ``(x, y)``, counter-clockwise."""
    boxes = boxes.to(torch.float64) if boxes.dtype != torch.float64 else boxes
    signs = boxes.new_tensor(_SIGNS)  # (4, 2)
    local = boxes[:, None, 3:5].abs() * signs[None]  # (N, 4, 2)
    c, s = torch.cos(boxes[:, 6])[:, None], torch.sin(boxes[:, 6])[:, None]
    x = local[..., 0] * c - local[..., 1] * s + boxes[:, 0:1]
    y = local[..., 0] * s + local[..., 1] * c + boxes[:, 1:2]
    return torch.stack([x, y], dim=-1)


def _cross(ax: torch.Tensor, ay: torch.Tensor, bx: torch.Tensor, by: torch.Tensor) -> torch.Tensor:
    return ax * by - ay * bx


def _inside(points: torch.Tensor, poly: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    """Whether points (P, K, 2) lie in the CCW convex quads (P, 4, 2) (boundary included)."""
    v0 = poly  # (P, 4, 2)
    edge = torch.roll(poly, -1, dims=1) - poly
    rel = points[:, :, None, :] - v0[:, None, :, :]  # (P, K, 4, 2)
    side = _cross(edge[:, None, :, 0], edge[:, None, :, 1], rel[..., 0], rel[..., 1])
    return (side >= -eps[:, None, None]).all(dim=-1)


def _quad_intersection_area(pa: torch.Tensor, pb: torch.Tensor) -> torch.Tensor:
    """Exact area of the intersection of CCW rectangles ``pa[i]`` and ``pb[i]`` (P, 4, 2) → (P,)."""
    p = pa.shape[0]
    scale = torch.maximum(pa.abs().amax(dim=(1, 2)), pb.abs().amax(dim=(1, 2))).clamp(min=1.0)
    eps = 1e-12 * scale * scale
    a_in_b = _inside(pa, pb, eps)  # (P, 4)
    b_in_a = _inside(pb, pa, eps)
    # edge crossings: edge i of a (p1 -> p2) with edge j of b (q1 -> q2)
    r = torch.roll(pa, -1, dims=1) - pa  # (P, 4, 2)
    s = torch.roll(pb, -1, dims=1) - pb
    rx, ry = r[:, :, None, 0], r[:, :, None, 1]  # (P, 4, 1)
    sx, sy = s[:, None, :, 0], s[:, None, :, 1]  # (P, 1, 4)
    qp = pb[:, None, :, :] - pa[:, :, None, :]  # (P, 4, 4, 2)
    denom = _cross(rx, ry, sx, sy)  # (P, 4, 4)
    ok = denom.abs() > 1e-14 * scale[:, None, None] ** 2
    safe = torch.where(ok, denom, torch.ones_like(denom))
    t = _cross(qp[..., 0], qp[..., 1], sx, sy) / safe
    u = _cross(qp[..., 0], qp[..., 1], rx, ry) / safe
    ok = ok & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    cross_pts = pa[:, :, None, :] + t[..., None] * r[:, :, None, :]  # (P, 4, 4, 2)
    pts = torch.cat([pa, pb, cross_pts.reshape(p, 16, 2)], dim=1)  # (P, 24, 2)
    valid = torch.cat([a_in_b, b_in_a, ok.reshape(p, 16)], dim=1)  # (P, 24)
    count = valid.sum(dim=1)
    w = valid.to(pts.dtype)
    centre = (pts * w[..., None]).sum(dim=1) / count.clamp(min=1)[:, None].to(pts.dtype)
    rel = pts - centre[:, None, :]
    angle = torch.atan2(rel[..., 1], rel[..., 0])
    angle = torch.where(valid, angle, torch.full_like(angle, 10.0))  # invalid ones sort last
    order = torch.argsort(angle, dim=1)
    rel = torch.gather(rel, 1, order[..., None].expand(-1, -1, 2))
    valid_sorted = torch.gather(valid, 1, order)
    first = rel[:, :1, :].expand_as(rel)
    rel = torch.where(valid_sorted[..., None], rel, first)  # repeats of the first vertex add 0
    nxt = torch.roll(rel, -1, dims=1)
    area = 0.5 * _cross(rel[..., 0], rel[..., 1], nxt[..., 0], nxt[..., 1]).sum(dim=1)
    return torch.where(count >= 3, area.clamp(min=0.0), torch.zeros_like(area))


def boxes_bev_intersection_paired(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """BEV intersection areas of ``a[i]`` and ``b[i]``: (P, 7) each → (P,) float64."""
    a64, b64 = _check(a, "boxes_bev_intersection_paired a"), _check(b, "b")
    if a64.shape[0] != b64.shape[0]:
        raise BoxShapeError(
            f"paired boxes need equal counts, got {a64.shape[0]} and {b64.shape[0]}"
        )
    out = a64.new_zeros(a64.shape[0])
    for start in range(0, a64.shape[0], _CHUNK_PAIRS):
        sl = slice(start, start + _CHUNK_PAIRS)
        out[sl] = _quad_intersection_area(bev_corners(a64[sl]), bev_corners(b64[sl]))
    area_a = (a64[:, 3] * a64[:, 4]).abs()
    area_b = (b64[:, 3] * b64[:, 4]).abs()
    smaller = torch.minimum(area_a, area_b)
    out = torch.minimum(out, smaller)
    return torch.where(out >= smaller * (1.0 - 1e-10), smaller, out)


def candidate_pairs(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index pairs ``(i, j)`` of float64 boxes (N, 7), (M, 7) whose circumscribed BEV circles meet
    (only they can overlap), ordered by ``i`` then ``j``; two (P,) int64 tensors."""
    ra = 0.5 * torch.hypot(a[:, 3], a[:, 4])
    rb = 0.5 * torch.hypot(b[:, 3], b[:, 4])
    ii, jj = [], []
    rows = max(1, _CHUNK_PAIRS * 4 // max(1, b.shape[0]))
    for start in range(0, a.shape[0], rows):
        sl = slice(start, start + rows)
        diff = a[sl, None, 0:2] - b[None, :, 0:2]
        dist = torch.hypot(diff[..., 0], diff[..., 1])
        hit = (dist <= (ra[sl, None] + rb[None, :]) * (1 + 1e-9)).nonzero()
        ii.append(hit[:, 0] + start)
        jj.append(hit[:, 1])
    if not ii:
        empty = torch.zeros(0, dtype=torch.long, device=a.device)
        return empty, empty
    return torch.cat(ii), torch.cat(jj)


def _overlap_matrix(a: torch.Tensor, b: torch.Tensor, with_height: bool) -> torch.Tensor:
    a64, b64 = _check(a, "a"), _check(b, "b")
    n, m = a64.shape[0], b64.shape[0]
    out = a64.new_zeros((n, m))
    if n == 0 or m == 0:
        return out.to(a.dtype if a.dtype.is_floating_point else torch.float32)
    ii, jj = candidate_pairs(a64, b64)
    if ii.numel():
        inter = boxes_bev_intersection_paired(a64[ii], b64[jj])
        if with_height:
            top = torch.minimum(a64[ii, 2] + a64[ii, 5] / 2, b64[jj, 2] + b64[jj, 5] / 2)
            bottom = torch.maximum(a64[ii, 2] - a64[ii, 5] / 2, b64[jj, 2] - b64[jj, 5] / 2)
            inter = inter * (top - bottom).clamp(min=0.0)
            size_a = (a64[ii, 3] * a64[ii, 4] * a64[ii, 5]).abs()
            size_b = (b64[jj, 3] * b64[jj, 4] * b64[jj, 5]).abs()
        else:
            size_a = (a64[ii, 3] * a64[ii, 4]).abs()
            size_b = (b64[jj, 3] * b64[jj, 4]).abs()
        union = size_a + size_b - inter
        iou = torch.where(union > 0, inter / union.clamp(min=1e-300), torch.zeros_like(inter))
        out[ii, jj] = iou.clamp(0.0, 1.0)
    return out.to(a.dtype if a.dtype.is_floating_point else torch.float32)


def boxes_bev_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotated BEV IoU: (N, 7) and (M, 7) LiDAR boxes → (N, M); identical boxes give 1."""
    return _overlap_matrix(a, b, with_height=False)


def boxes_iou3d(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """3D IoU: rotated BEV intersection × z overlap of ``z ± dz/2``; (N, 7), (M, 7) → (N, M)."""
    return _overlap_matrix(a, b, with_height=True)


def boxes_nearest_bev(boxes: torch.Tensor) -> torch.Tensor:
    """(N, ≥7) boxes → (N, 4) axis-aligned BEV boxes ``(x1, y1, x2, y2)``.

    The yaw is snapped to the nearest multiple of π/2: a box nearer to 90° than to 0° swaps its
    length and width (OpenPCDet's "nearest BEV", used for anchor assignment).
    """
    yaw = boxes[:, 6]
    folded = yaw - torch.floor(yaw / torch.pi + 0.5) * torch.pi  # in [-π/2, π/2)
    swap = folded.abs() > torch.pi / 4
    half_x = torch.where(swap, boxes[:, 4], boxes[:, 3]).abs() / 2
    half_y = torch.where(swap, boxes[:, 3], boxes[:, 4]).abs() / 2
    return torch.stack(
        [boxes[:, 0] - half_x, boxes[:, 1] - half_y, boxes[:, 0] + half_x, boxes[:, 1] + half_y],
        dim=1,
    )


def boxes_nearest_bev_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Axis-aligned IoU of the nearest-BEV boxes: (N, 7), (M, 7) → (N, M)."""
    return box_iou(boxes_nearest_bev(a), boxes_nearest_bev(b))
