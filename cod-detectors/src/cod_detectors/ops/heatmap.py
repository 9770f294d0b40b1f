"""Gaussian heatmap targets for centre-based heads.

A centre heatmap has one channel per class over the BEV feature map ``(C, H, W)``: row ``y``
(LiDAR y), column ``x`` (LiDAR x). Each object paints a 2D Gaussian at the cell holding its
centre; the peak is exactly 1 at that cell, and where objects overlap the larger value wins.

- Radius: CornerNet's rule as CenterNet and CenterPoint implement it (:func:`gaussian_radius`):
  the largest corner shift such that a box of the object's BEV size ``(dx, dy)`` (in cells)
  still overlaps the true box with IoU ``min_overlap`` in each of three cases, with the
  CenterNet convention that each quadratic's root is taken as ``(b + sqrt(b² - 4ac)) / 2``.
  It is truncated to an integer and raised to ``min_radius`` (2 in CenterPoint).
- Kernel: ``exp(-(u² + v²) / (2σ²))`` on the ``(2r + 1)²`` window with ``σ = (2r + 1) / 6``;
  values below ``eps`` (``finfo(float32).eps``) times the peak are zeroed (as in CenterNet).

:func:`assign_center_targets` builds a batch's heatmaps and regression targets; the heatmap is
trained with CenterNet's penalty-reduced focal loss (``ops.losses.gaussian_focal_loss``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from cod_detectors.ops.center_coder import CenterBoxCoder

#: Relative cut-off of the Gaussian kernel (CenterNet's ``np.finfo(np.float32).eps``).
GAUSSIAN_EPS = float(torch.finfo(torch.float32).eps)


class HeatmapError(ValueError):
    """Inconsistent input to the heatmap target builders."""


def gaussian_radius(dx: torch.Tensor, dy: torch.Tensor, min_overlap: float) -> torch.Tensor:
    """CornerNet Gaussian radius (CenterNet / CenterPoint form) of boxes ``dx × dy`` cells.

    Args:
        dx: (M,) box length along the feature map's x axis, in cells (float).
        dy: (M,) box width along y, in cells.
        min_overlap: the IoU a box displaced by the radius must keep (CenterPoint: 0.1).

    Returns:
        (M,) float radii (not yet truncated nor clamped; see :func:`heatmap_radius`).
    """
    if not 0.0 < float(min_overlap) < 1.0:
        raise HeatmapError(f"gaussian_radius: min_overlap must be in (0, 1), got {min_overlap}")
    dx, dy = torch.as_tensor(dx, dtype=torch.float32), torch.as_tensor(dy, dtype=torch.float32)
    o = float(min_overlap)
    # Case 1: both corners move inwards/outwards together.
    b1 = dx + dy
    c1 = dx * dy * (1 - o) / (1 + o)
    r1 = (b1 + torch.sqrt(b1**2 - 4 * c1)) / 2
    # Case 2: both corners move inwards.
    b2 = 2 * (dx + dy)
    c2 = (1 - o) * dx * dy
    r2 = (b2 + torch.sqrt(b2**2 - 16 * c2)) / 2
    # Case 3: both corners move outwards.
    a3 = 4 * o
    b3 = -2 * o * (dx + dy)
    c3 = (o - 1) * dx * dy
    r3 = (b3 + torch.sqrt(b3**2 - 4 * a3 * c3)) / 2
    return torch.minimum(torch.minimum(r1, r2), r3)


def heatmap_radius(
    dx: torch.Tensor, dy: torch.Tensor, min_overlap: float, min_radius: int
) -> torch.Tensor:
    """Integer radii ``max(int(gaussian_radius), min_radius)`` as ``(M,)`` int64."""
    radius = gaussian_radius(dx, dy, min_overlap).floor().to(torch.int64)
    return radius.clamp(min=int(min_radius))


def gaussian_kernel(radius: int) -> torch.Tensor:
    """The ``(2r + 1, 2r + 1)`` kernel of radius ``r``: peak 1, σ = (2r + 1) / 6."""
    r = int(radius)
    if r < 0:
        raise HeatmapError(f"gaussian_kernel: radius must be >= 0, got {radius}")
    offsets = torch.arange(-r, r + 1, dtype=torch.float32)
    sigma = (2 * r + 1) / 6.0
    kernel = torch.exp(-(offsets[None, :] ** 2 + offsets[:, None] ** 2) / (2 * sigma * sigma))
    return torch.where(kernel < GAUSSIAN_EPS * kernel.max(), torch.zeros_like(kernel), kernel)


def draw_gaussians(
    heatmap: torch.Tensor,
    classes: torch.Tensor,
    centers: torch.Tensor,
    radii: torch.Tensor,
) -> torch.Tensor:
    """Paint one Gaussian per object into ``heatmap`` (element-wise maximum), vectorized.

    Args:
        heatmap: (C, H, W) float map; updated in place and returned.
        classes: (M,) int64 channel of each object, in ``[0, C)``.
        centers: (M, 2) int64 ``(x, y)`` peak cells, inside ``[0, W) × [0, H)``.
        radii: (M,) int64 radii >= 0.

    Returns:
        ``heatmap``, where each object's window holds at least its kernel
        (:func:`gaussian_kernel`), clipped at the map border.
    """
    if heatmap.dim() != 3:
        raise HeatmapError(f"draw_gaussians: heatmap must be (C, H, W), got {tuple(heatmap.shape)}")
    m = int(classes.shape[0])
    if m == 0:
        return heatmap
    if centers.shape != (m, 2) or radii.shape != (m,):
        raise HeatmapError(
            f"draw_gaussians: classes (M,), centers (M, 2), radii (M,) needed, got"
            f" {tuple(classes.shape)}, {tuple(centers.shape)}, {tuple(radii.shape)}"
        )
    h, w = heatmap.shape[1:]
    device = heatmap.device
    radii = radii.to(device=device, dtype=torch.int64)
    r_max = int(radii.max())
    offsets = torch.arange(-r_max, r_max + 1, device=device)
    du = offsets[None, None, :]  # along x
    dv = offsets[None, :, None]  # along y
    r = radii[:, None, None]
    sigma = (2 * r + 1).to(heatmap.dtype) / 6.0
    values = torch.exp(-(du**2 + dv**2).to(heatmap.dtype) / (2 * sigma * sigma))  # (M, D, D)
    inside = (du.abs() <= r) & (dv.abs() <= r) & (values >= GAUSSIAN_EPS)
    cx = centers[:, 0].to(device)[:, None, None] + du
    cy = centers[:, 1].to(device)[:, None, None] + dv
    inside &= (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
    channel = classes.to(device)[:, None, None].expand_as(values)
    flat_index = (channel * h + cy.expand_as(values)) * w + cx.expand_as(values)
    flat = heatmap.view(-1)
    flat.scatter_reduce_(0, flat_index[inside], values[inside], reduce="amax", include_self=True)
    return heatmap


@dataclass(kw_only=True, eq=False)
class CenterTargets:
    """Training targets of a centre head for a batch.

    Attributes:
        heatmap: (B, C, H, W) Gaussian targets.
        batch_index: (N,) int64 sample of each positive object.
        cell_index: (N,) int64 flat cell ``iy * W + ix`` of its centre.
        codes: (N, 8) regression codes (:class:`~cod_detectors.ops.center_coder.CenterBoxCoder`).
        labels: (N,) int64 class channel.
    """

    heatmap: torch.Tensor
    batch_index: torch.Tensor
    cell_index: torch.Tensor
    codes: torch.Tensor
    labels: torch.Tensor

    @property
    def num_objects(self) -> int:
        return int(self.labels.shape[0])


def assign_center_targets(
    boxes: Sequence[torch.Tensor],
    labels: Sequence[torch.Tensor],
    *,
    coder: CenterBoxCoder,
    num_classes: int,
    gaussian_overlap: float = 0.1,
    min_radius: int = 2,
    max_objects: int = 500,
) -> CenterTargets:
    """Heatmaps and regression targets for B samples of LiDAR boxes.

    Args:
        boxes: B tensors (M_i, 7) in the LiDAR frame.
        labels: B tensors (M_i,) int64; objects with a label outside ``[0, num_classes)`` (the
            ignore label -1 included), a non-positive BEV size, or a centre outside the feature
            map are not targets.
        coder: the head's box coder (feature map geometry).
        num_classes: heatmap channels.
        gaussian_overlap: CornerNet ``min_overlap`` for the radius.
        min_radius: smallest radius in cells.
        max_objects: at most this many objects per sample (the first ones), as CenterPoint.
    """
    if len(boxes) != len(labels):
        raise HeatmapError(
            f"assign_center_targets: {len(boxes)} box tensors but {len(labels)} label tensors"
        )
    h, w = coder.feature_map_size
    device = boxes[0].device if len(boxes) else torch.device("cpu")
    heatmap = torch.zeros((len(boxes), num_classes, h, w), device=device)
    batch_ids, cell_ids, codes_all, labels_all = [], [], [], []
    for b, (bx, lb) in enumerate(zip(boxes, labels)):
        if bx.dim() != 2 or bx.shape[1] != 7 or lb.shape != (bx.shape[0],):
            raise HeatmapError(
                f"assign_center_targets: sample {b}: boxes must be (M, 7) and labels (M,), got"
                f" {tuple(bx.shape)} and {tuple(lb.shape)}"
            )
        bx = bx.to(device=device, dtype=torch.float32)
        lb = lb.to(device=device, dtype=torch.int64)
        keep = (lb >= 0) & (lb < num_classes) & (bx[:, 3:6] > 0).all(dim=1)
        bx, lb = bx[keep], lb[keep]
        cells, codes = coder.encode(bx)
        inside = coder.in_map(cells)
        bx, lb, cells, codes = bx[inside], lb[inside], cells[inside], codes[inside]
        bx, lb, cells, codes = (
            bx[:max_objects],
            lb[:max_objects],
            cells[:max_objects],
            codes[:max_objects],
        )
        sizes = coder.box_sizes(bx)
        radii = heatmap_radius(sizes[:, 0], sizes[:, 1], gaussian_overlap, min_radius)
        draw_gaussians(heatmap[b], lb, cells, radii)
        batch_ids.append(torch.full_like(lb, b))
        cell_ids.append(cells[:, 1] * w + cells[:, 0])
        codes_all.append(codes)
        labels_all.append(lb)
    if not batch_ids:
        empty = torch.zeros((0,), dtype=torch.int64, device=device)
        return CenterTargets(
            heatmap=heatmap,
            batch_index=empty,
            cell_index=empty,
            codes=torch.zeros((0, 8), device=device),
            labels=empty,
        )
    return CenterTargets(
        heatmap=heatmap,
        batch_index=torch.cat(batch_ids),
        cell_index=torch.cat(cell_ids),
        codes=torch.cat(codes_all),
        labels=torch.cat(labels_all),
    )
