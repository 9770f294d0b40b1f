"""Box overlaps: 2D image boxes, rotated bird's-eye-view boxes and 3D boxes (camera frame).

Box layouts:

- 2D: ``(x1, y1, x2, y2)`` pixels.
- 3D: KITTI camera-frame boxes ``(x, y, z, h, w, l, ry)``: ``(x, y, z)`` is the *bottom*
  centre in the rectified camera frame (x right, y down, z forward), ``h, w, l`` the height,
  width and length in metres, ``ry`` the yaw about the camera y axis. The bird's-eye view is
  the x-z plane; the box spans ``[y - h, y]`` vertically (y points down).

``criterion`` selects the denominator as in the KITTI devkit: ``"union"`` (IoU), ``"a"``
(intersection over the area/volume of the first box, used for DontCare regions) or ``"b"``.

Matrix functions (``iou_2d``, ``iou_bev``, ``iou_3d``) take ``(N, ·)`` and ``(M, ·)`` arrays
and return ``(N, M)``; the ``*_paired`` functions take two ``(P, ·)`` arrays and return
``(P,)`` for the pairs row by row. The BEV intersection is the exact area of the
intersection of two convex quadrilaterals, computed for all pairs at once with numpy;
identical boxes give exactly 1.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = [
    "bev_corners",
    "bev_intersection_paired",
    "iou_2d",
    "iou_2d_paired",
    "iou_3d",
    "iou_3d_paired",
    "iou_bev",
    "iou_bev_paired",
]

Criterion = Literal["union", "a", "b"]
_CHUNK_PAIRS = 200_000
# relative tolerance below which an intersection equal to the smaller area is snapped to it
_SNAP = 1e-10


def _as_boxes(boxes: np.ndarray, width: int, name: str) -> np.ndarray:
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name}: expected an (N, {width}) array, got shape {arr.shape}")
    return arr


def _ratio(inter: np.ndarray, area_a: np.ndarray, area_b: np.ndarray, criterion: str) -> np.ndarray:
    if criterion == "union":
        denom = area_a + area_b - inter
    elif criterion == "a":
        denom = area_a
    elif criterion == "b":
        denom = area_b
    else:
        raise ValueError(f"unknown criterion {criterion!r}; use 'union', 'a' or 'b'")
    out = np.zeros_like(inter)
    np.divide(inter, denom, out=out, where=denom > 0)
    return out


def iou_2d_paired(a: np.ndarray, b: np.ndarray, *, criterion: Criterion = "union") -> np.ndarray:
    """Overlap of 2D boxes ``a[i]`` and ``b[i]``; ``(P, 4)`` each → ``(P,)``.

    As the devkit's ``imageBoxOverlap``: 0 when the intersection has no positive width or
    height; areas are ``(x2 - x1) * (y2 - y1)``.
    """
    a = _as_boxes(a, 4, "a")
    b = _as_boxes(b, 4, "b")
    w = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    h = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    positive = (w > 0) & (h > 0)
    inter = np.where(positive, w * h, 0.0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    out = _ratio(inter, area_a, area_b, criterion)
    return np.where(positive, out, 0.0)


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) camera boxes → (N, 4, 2) bird's-eye corners ``(x, z)``, counter-clockwise.

    The devkit's ``toPolygon``: a corner at ``(a, b)`` in the box frame (``a`` along the
    length, ``b`` along the width) lies at ``(x + cos(ry) a + sin(ry) b, z - sin(ry) a +
    cos(ry) b)``. Sizes are taken by absolute value (the KITTI "not given" -1 gives a unit
    square, as in the devkit).
    """
    boxes = _as_boxes(boxes, 7, "boxes")
    half_l = np.abs(boxes[:, 5]) / 2.0
    half_w = np.abs(boxes[:, 4]) / 2.0
    a = np.stack([half_l, -half_l, -half_l, half_l], axis=1)
    b = np.stack([half_w, half_w, -half_w, -half_w], axis=1)
    c = np.cos(boxes[:, 6])[:, None]
    s = np.sin(boxes[:, 6])[:, None]
    x = boxes[:, 0:1] + c * a + s * b
    z = boxes[:, 2:3] - s * a + c * b
    return np.stack([x, z], axis=2)


def _cross(ux: np.ndarray, uz: np.ndarray, vx: np.ndarray, vz: np.ndarray) -> np.ndarray:
    return ux * vz - uz * vx


def _quad_intersection_area(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """Exact area of the intersection of convex CCW quadrilaterals ``pa[i]`` and ``pb[i]``.

    ``pa``, ``pb``: (P, 4, 2). The intersection polygon's vertices are the corners of each
    quadrilateral inside the other plus the edge–edge crossings; they are ordered by angle
    about their centroid and the shoelace formula gives the area.
    """
    p = pa.shape[0]
    if p == 0:
        return np.zeros((0,))
    scale = 1.0 + np.maximum(np.abs(pa).max(axis=(1, 2)), np.abs(pb).max(axis=(1, 2)))
    tol = 1e-12 * scale[:, None, None] ** 2
    ea = np.roll(pa, -1, axis=1) - pa  # (P, 4, 2) edges of a
    eb = np.roll(pb, -1, axis=1) - pb

    def inside(points: np.ndarray, poly: np.ndarray, edges: np.ndarray) -> np.ndarray:
        # points (P, 4, 2) against every edge of poly: (P, 4 points, 4 edges)
        dx = points[:, :, None, 0] - poly[:, None, :, 0]
        dz = points[:, :, None, 1] - poly[:, None, :, 1]
        cr = _cross(edges[:, None, :, 0], edges[:, None, :, 1], dx, dz)
        return (cr >= -tol).all(axis=2)

    a_in_b = inside(pa, pb, eb)
    b_in_a = inside(pb, pa, ea)

    # edge i of a (p + t r) against edge k of b (q + u s)
    rx, rz = ea[:, :, None, 0], ea[:, :, None, 1]
    sx, sz = eb[:, None, :, 0], eb[:, None, :, 1]
    qpx = pb[:, None, :, 0] - pa[:, :, None, 0]
    qpz = pb[:, None, :, 1] - pa[:, :, None, 1]
    denom = _cross(rx, rz, sx, sz)
    norm = np.sqrt((rx * rx + rz * rz) * (sx * sx + sz * sz))
    ok = np.abs(denom) > 1e-12 * norm
    safe = np.where(ok, denom, 1.0)
    t = _cross(qpx, qpz, sx, sz) / safe
    u = _cross(qpx, qpz, rx, rz) / safe
    eps = 1e-12
    cross_ok = ok & (t >= -eps) & (t <= 1 + eps) & (u >= -eps) & (u <= 1 + eps)
    cx = pa[:, :, None, 0] + t * rx
    cz = pa[:, :, None, 1] + t * rz

    px = np.concatenate([pa[:, :, 0], pb[:, :, 0], cx.reshape(p, 16)], axis=1)  # (P, 24)
    pz = np.concatenate([pa[:, :, 1], pb[:, :, 1], cz.reshape(p, 16)], axis=1)
    valid = np.concatenate([a_in_b, b_in_a, cross_ok.reshape(p, 16)], axis=1)
    count = valid.sum(axis=1)
    safe_count = np.maximum(count, 1)
    mx = np.where(valid, px, 0.0).sum(axis=1) / safe_count
    mz = np.where(valid, pz, 0.0).sum(axis=1) / safe_count
    angle = np.where(valid, np.arctan2(pz - mz[:, None], px - mx[:, None]), np.inf)
    order = np.argsort(angle, axis=1, kind="stable")
    sx_ = np.take_along_axis(px - mx[:, None], order, axis=1)
    sz_ = np.take_along_axis(pz - mz[:, None], order, axis=1)
    idx = np.arange(24)[None, :]
    nxt = np.where(idx + 1 < count[:, None], idx + 1, 0)
    nx = np.take_along_axis(sx_, nxt, axis=1)
    nz = np.take_along_axis(sz_, nxt, axis=1)
    terms = np.where(idx < count[:, None], sx_ * nz - nx * sz_, 0.0)
    area = 0.5 * np.abs(terms.sum(axis=1))
    return np.where(count >= 3, area, 0.0)


def bev_intersection_paired(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bird's-eye intersection area (m²) of camera boxes ``a[i]`` and ``b[i]``; (P, 7) → (P,).

    Pairs whose bounding circles do not meet are 0 without further work; the rest go
    through the exact convex intersection in chunks (bounded memory).
    """
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    if a.shape != b.shape:
        raise ValueError(f"paired boxes need equal shapes, got {a.shape} and {b.shape}")
    area_a = np.abs(a[:, 4] * a[:, 5])
    area_b = np.abs(b[:, 4] * b[:, 5])
    radius = 0.5 * (np.hypot(a[:, 4], a[:, 5]) + np.hypot(b[:, 4], b[:, 5]))
    dist2 = (a[:, 0] - b[:, 0]) ** 2 + (a[:, 2] - b[:, 2]) ** 2
    near = np.flatnonzero((dist2 <= radius * radius) & (area_a > 0) & (area_b > 0))
    inter = np.zeros(a.shape[0])
    for start in range(0, near.size, _CHUNK_PAIRS):
        sel = near[start : start + _CHUNK_PAIRS]
        inter[sel] = _quad_intersection_area(bev_corners(a[sel]), bev_corners(b[sel]))
    smaller = np.minimum(area_a, area_b)
    inter = np.minimum(inter, smaller)
    return np.where(inter >= smaller * (1.0 - _SNAP), smaller, inter)


def iou_bev_paired(a: np.ndarray, b: np.ndarray, *, criterion: Criterion = "union") -> np.ndarray:
    """Bird's-eye overlap of camera boxes ``a[i]`` and ``b[i]``; (P, 7) each → (P,)."""
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    inter = bev_intersection_paired(a, b)
    return _ratio(inter, np.abs(a[:, 4] * a[:, 5]), np.abs(b[:, 4] * b[:, 5]), criterion)


def iou_3d_paired(
    a: np.ndarray,
    b: np.ndarray,
    *,
    criterion: Criterion = "union",
    bev_inter: np.ndarray | None = None,
) -> np.ndarray:
    """3D overlap of camera boxes ``a[i]`` and ``b[i]``; (P, 7) each → (P,).

    Intersection volume = BEV intersection area × vertical overlap of ``[y - h, y]``;
    volumes are ``h * w * l`` (the devkit's ``box3DOverlap``). ``bev_inter`` may pass a
    precomputed :func:`bev_intersection_paired`.
    """
    a = _as_boxes(a, 7, "a")
    b = _as_boxes(b, 7, "b")
    if bev_inter is None:
        bev_inter = bev_intersection_paired(a, b)
    ymax = np.minimum(a[:, 1], b[:, 1])
    ymin = np.maximum(a[:, 1] - a[:, 3], b[:, 1] - b[:, 3])
    inter = bev_inter * np.maximum(0.0, ymax - ymin)
    vol_a = a[:, 3] * a[:, 4] * a[:, 5]
    vol_b = b[:, 3] * b[:, 4] * b[:, 5]
    smaller = np.minimum(vol_a, vol_b)
    same = (inter > 0) & (smaller > 0) & (inter >= smaller * (1.0 - _SNAP))
    inter = np.where(same, smaller, inter)
    return _ratio(inter, vol_a, vol_b, criterion)


def _matrix(paired, a: np.ndarray, b: np.ndarray, width: int, criterion: Criterion) -> np.ndarray:
    a = _as_boxes(a, width, "a")
    b = _as_boxes(b, width, "b")
    ia, ib = np.meshgrid(np.arange(a.shape[0]), np.arange(b.shape[0]), indexing="ij")
    out = paired(a[ia.ravel()], b[ib.ravel()], criterion=criterion)
    return out.reshape(a.shape[0], b.shape[0])


def iou_2d(a: np.ndarray, b: np.ndarray, *, criterion: Criterion = "union") -> np.ndarray:
    """(N, 4) and (M, 4) image boxes → (N, M) overlaps."""
    return _matrix(iou_2d_paired, a, b, 4, criterion)


def iou_bev(a: np.ndarray, b: np.ndarray, *, criterion: Criterion = "union") -> np.ndarray:
    """(N, 7) and (M, 7) camera boxes → (N, M) bird's-eye (x-z plane) overlaps."""
    return _matrix(iou_bev_paired, a, b, 7, criterion)


def iou_3d(a: np.ndarray, b: np.ndarray, *, criterion: Criterion = "union") -> np.ndarray:
    """(N, 7) and (M, 7) camera boxes → (N, M) 3D overlaps."""
    return _matrix(iou_3d_paired, a, b, 7, criterion)
