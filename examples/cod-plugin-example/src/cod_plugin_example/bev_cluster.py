"""A detector without learning: ground removal, BEV connected components, oriented boxes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy import ndimage
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.structures import Batch, Detections3D

#: Typical (length, width, height) per class, used to name a cluster by its size.
TYPICAL_SIZES = {
    "Car": (3.9, 1.6, 1.56),
    "Pedestrian": (0.8, 0.6, 1.73),
    "Cyclist": (1.76, 0.6, 1.73),
}


class BevClusterDetector(nn.Module):
    """Clusters above-ground points on a bird's-eye grid and fits one oriented box per cluster.

    Args:
        class_names: classes to name clusters with (by nearest typical size).
        point_cloud_range: ``[x_min, y_min, z_min, x_max, y_max, z_max]`` in the LiDAR frame.
        cell_size: grid cell (metres).
        ground_clearance: points less than this above the estimated ground are ground.
        min_points: smallest cluster kept.
    """

    def __init__(
        self,
        *,
        class_names: Sequence[str],
        point_cloud_range: Sequence[float],
        cell_size: float = 0.2,
        ground_clearance: float = 0.25,
        min_points: int = 8,
    ) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        self.point_cloud_range = np.asarray(point_cloud_range, dtype=np.float64)
        self.cell_size = float(cell_size)
        self.ground_clearance = float(ground_clearance)
        self.min_points = int(min_points)

    def forward(self, batch: Batch) -> Detector3DOutput:
        """Detections per sample; no losses (nothing to learn)."""
        return Detector3DOutput(losses={}, detections=[self._detect(p) for p in batch.points])

    def _detect(self, points: torch.Tensor) -> Detections3D:
        device = points.device
        xyz = points[:, :3].detach().cpu().numpy().astype(np.float64)
        lo, hi = self.point_cloud_range[:3], self.point_cloud_range[3:]
        xyz = xyz[np.all(np.isfinite(xyz), axis=1) & np.all((xyz >= lo) & (xyz < hi), axis=1)]
        if len(xyz) < self.min_points:
            return Detections3D.empty(device)
        ground = np.percentile(xyz[:, 2], 10)
        above = xyz[xyz[:, 2] > ground + self.ground_clearance]
        if len(above) < self.min_points:
            return Detections3D.empty(device)
        shape = np.ceil((hi[:2] - lo[:2]) / self.cell_size).astype(int)
        cells = np.floor((above[:, :2] - lo[:2]) / self.cell_size).astype(int)
        grid = np.zeros(shape, dtype=bool)
        grid[cells[:, 0], cells[:, 1]] = True
        labels, _count = ndimage.label(grid, structure=np.ones((3, 3), dtype=int))
        point_cluster = labels[cells[:, 0], cells[:, 1]]
        boxes, scores, classes = [], [], []
        for cluster in np.unique(point_cluster):
            members = above[point_cluster == cluster]
            if len(members) < self.min_points:
                continue
            box = self._fit_box(members, ground)
            boxes.append(box)
            classes.append(self._classify(box))
            scores.append(1.0 - np.exp(-len(members) / 50.0))
        if not boxes:
            return Detections3D.empty(device)
        return Detections3D(
            boxes=torch.tensor(np.array(boxes), dtype=torch.float32, device=device),
            scores=torch.tensor(scores, dtype=torch.float32, device=device),
            labels=torch.tensor(classes, dtype=torch.int64, device=device),
        )

    @staticmethod
    def _fit_box(members: np.ndarray, ground: float) -> np.ndarray:
        """The smallest-area rectangle over 90 headings (1° steps), from the ground to the top."""
        xy = members[:, :2]
        angles = np.deg2rad(np.arange(0, 90))
        c, s = np.cos(angles), np.sin(angles)
        u = xy[:, 0:1] * c + xy[:, 1:2] * s  # (P, 90) along each heading
        v = -xy[:, 0:1] * s + xy[:, 1:2] * c
        extent_u, extent_v = u.max(0) - u.min(0), v.max(0) - v.min(0)
        best = int(np.argmin(extent_u * extent_v))
        cu = (u[:, best].max() + u[:, best].min()) / 2
        cv = (v[:, best].max() + v[:, best].min()) / 2
        yaw = angles[best]
        length, width = extent_u[best], extent_v[best]
        if width > length:
            length, width, yaw = width, length, yaw + np.pi / 2
        x = cu * c[best] - cv * s[best]
        y = cu * s[best] + cv * c[best]
        top = members[:, 2].max()
        height = max(top - ground, 0.1)
        return np.array([x, y, ground + height / 2, max(length, 0.1), max(width, 0.1), height, yaw])

    def _classify(self, box: np.ndarray) -> int:
        sizes = {n: TYPICAL_SIZES.get(n, (1.0, 1.0, 1.0)) for n in self.class_names}
        distances = [
            np.abs(np.log(box[3:6] / np.asarray(sizes[n]))).sum() for n in self.class_names
        ]
        return int(np.argmin(distances))
