"""Centre-based box coder: LiDAR boxes ⇄ (BEV cell, regression code) on a strided feature map.

Feature map geometry: the voxel grid of ``point_cloud_range`` / ``voxel_size`` seen at
``feature_map_stride``; cell ``(ix, iy)`` covers LiDAR x in
``[x_min + ix·s·vx, x_min + (ix + 1)·s·vx)`` and y likewise (``s`` the stride). The map is
``(H, W) = (ceil(gy / s), ceil(gx / s))`` with ``(gx, gy)`` the voxel grid size.

Code of a box ``(x, y, z, dx, dy, dz, yaw)`` at cell ``(ix, iy)`` (8 numbers, CenterPoint's):

    ``(u - ix, v - iy, z, log dx, log dy, log dz, cos yaw, sin yaw)``

with ``u = (x - x_min) / (vx·s)`` and ``v = (y - y_min) / (vy·s)`` the box centre in cell
units; the cell is ``(floor u, floor v)``, so the offsets are in ``[0, 1)``. Decoding inverts
this exactly; the yaw comes back as ``atan2(sin, cos)``, in (-π, π].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

#: Number of values in a centre code and their names, in order.
CODE_SIZE = 8
CODE_NAMES = ("offset_x", "offset_y", "z", "log_dx", "log_dy", "log_dz", "cos_yaw", "sin_yaw")


class CenterCoderError(ValueError):
    """Bad coder geometry or box tensors."""


@dataclass(frozen=True, kw_only=True)
class CenterBoxCoder:
    """Encodes LiDAR boxes as CenterPoint codes on a strided BEV map, and decodes them.

    Attributes:
        point_cloud_range: ``(x_min, y_min, z_min, x_max, y_max, z_max)`` metres.
        voxel_size: ``(vx, vy)`` or ``(vx, vy, vz)`` metres; only x and y are used.
        feature_map_stride: cells of the voxel grid per feature map cell.
    """

    point_cloud_range: Sequence[float]
    voxel_size: Sequence[float]
    feature_map_stride: int

    def __post_init__(self) -> None:
        prange = tuple(float(v) for v in self.point_cloud_range)
        vsize = tuple(float(v) for v in self.voxel_size)
        if len(prange) != 6 or prange[3] <= prange[0] or prange[4] <= prange[1]:
            raise CenterCoderError(
                f"CenterBoxCoder: point_cloud_range must be 6 numbers with max > min, got {prange}"
            )
        if len(vsize) not in (2, 3) or any(v <= 0 for v in vsize):
            raise CenterCoderError(
                f"CenterBoxCoder: voxel_size must be 2 or 3 positive numbers, got {vsize}"
            )
        if int(self.feature_map_stride) < 1:
            raise CenterCoderError(
                f"CenterBoxCoder: feature_map_stride must be >= 1, got {self.feature_map_stride}"
            )
        object.__setattr__(self, "point_cloud_range", prange)
        object.__setattr__(self, "voxel_size", vsize)
        object.__setattr__(self, "feature_map_stride", int(self.feature_map_stride))

    @property
    def cell_size(self) -> tuple[float, float]:
        """``(x, y)`` size of one feature map cell in metres."""
        s = self.feature_map_stride
        return self.voxel_size[0] * s, self.voxel_size[1] * s

    @property
    def feature_map_size(self) -> tuple[int, int]:
        """``(H, W)`` of the feature map: ``ceil(grid / stride)`` (as stride-2 convs give)."""
        prange, (vx, vy), s = self.point_cloud_range, self.voxel_size[:2], self.feature_map_stride
        gx = round((prange[3] - prange[0]) / vx)
        gy = round((prange[4] - prange[1]) / vy)
        return math.ceil(gy / s), math.ceil(gx / s)

    def box_centers(self, boxes: torch.Tensor) -> torch.Tensor:
        """(M, 2) box centres ``(u, v)`` in feature map cell units (float)."""
        _check_boxes(boxes)
        cx, cy = self.cell_size
        u = (boxes[:, 0] - self.point_cloud_range[0]) / cx
        v = (boxes[:, 1] - self.point_cloud_range[1]) / cy
        return torch.stack([u, v], dim=1)

    def box_sizes(self, boxes: torch.Tensor) -> torch.Tensor:
        """(M, 2) BEV box sizes ``(dx, dy)`` in feature map cells."""
        _check_boxes(boxes)
        cx, cy = self.cell_size
        return torch.stack([boxes[:, 3] / cx, boxes[:, 4] / cy], dim=1)

    def encode(self, boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Boxes → ``(cells (M, 2) int64 (ix, iy), codes (M, 8))``.

        Cells may lie outside the map for boxes outside the range; callers drop those
        (:meth:`in_map`). Sizes must be positive.
        """
        _check_boxes(boxes)
        if boxes.shape[0] and not bool((boxes[:, 3:6] > 0).all()):
            raise CenterCoderError("CenterBoxCoder.encode: box sizes (dx, dy, dz) must be > 0")
        centers = self.box_centers(boxes)
        cells = torch.floor(centers)
        offsets = centers - cells
        codes = torch.cat(
            [
                offsets,
                boxes[:, 2:3],
                torch.log(boxes[:, 3:6]),
                torch.cos(boxes[:, 6:7]),
                torch.sin(boxes[:, 6:7]),
            ],
            dim=1,
        )
        return cells.to(torch.int64), codes

    def in_map(self, cells: torch.Tensor) -> torch.Tensor:
        """(M,) bool: cells ``(ix, iy)`` inside the feature map."""
        h, w = self.feature_map_size
        return (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)

    def decode(self, cells: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """``cells (K, 2) (ix, iy)`` and ``codes (K, 8)`` → LiDAR boxes ``(K, 7)``."""
        if codes.dim() != 2 or codes.shape[1] != CODE_SIZE:
            raise CenterCoderError(
                f"CenterBoxCoder.decode: codes must be (K, {CODE_SIZE}), got {tuple(codes.shape)}"
            )
        if cells.shape != (codes.shape[0], 2):
            raise CenterCoderError(
                f"CenterBoxCoder.decode: cells must be ({codes.shape[0]}, 2), got {tuple(cells.shape)}"
            )
        cx, cy = self.cell_size
        cells = cells.to(codes.dtype)
        x = (cells[:, 0] + codes[:, 0]) * cx + self.point_cloud_range[0]
        y = (cells[:, 1] + codes[:, 1]) * cy + self.point_cloud_range[1]
        dims = torch.exp(codes[:, 3:6])
        yaw = torch.atan2(codes[:, 7], codes[:, 6])
        return torch.stack([x, y, codes[:, 2], dims[:, 0], dims[:, 1], dims[:, 2], yaw], dim=1)


def _check_boxes(boxes: torch.Tensor) -> None:
    if not isinstance(boxes, torch.Tensor) or boxes.dim() != 2 or boxes.shape[1] != 7:
        shape = tuple(boxes.shape) if isinstance(boxes, torch.Tensor) else type(boxes)
        raise CenterCoderError(f"CenterBoxCoder: boxes must be (M, 7), got {shape}")
