"""Anchor boxes on a BEV feature map (OpenPCDet's ``AnchorGenerator`` layout).

An :class:`AnchorConfig` gives one class's anchor sizes ``(dx, dy, dz)``, yaw rotations and
bottom heights (the anchor's z centre is ``bottom + dz / 2``). On a feature map of ``(ny, nx)``
cells covering ``point_cloud_range`` the anchors of a class sit at
``x = x_min + i (x_max - x_min) / (nx - 1)`` (both edges included) — or at cell centres
``x_min + (i + 0.5) (x_max - x_min) / nx`` with ``align_center`` — and likewise in y.

:func:`generate_anchors` returns ``(ny, nx, A, 7)`` LiDAR boxes: per cell the anchor types of
all classes in class order, each class's types ordered size-major then rotation, height innermost
(``A = Σ sizes × rotations × heights``), and ``(A,)`` the class index of each type. A head with
``A`` anchors per location and outputs ``(B, A * k, ny, nx)`` matches the flattened
``(ny * nx * A, 7)`` anchors after ``permute(0, 2, 3, 1).reshape(B, -1, k)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["AnchorConfig", "generate_anchors"]


@dataclass(frozen=True, kw_only=True)
class AnchorConfig:
    """One class's anchors and its assignment thresholds (nearest-BEV IoU)."""

    class_name: str
    sizes: tuple[tuple[float, float, float], ...]
    rotations: tuple[float, ...]
    bottom_heights: tuple[float, ...]
    matched_threshold: float
    unmatched_threshold: float
    align_center: bool = False

    @property
    def num_types(self) -> int:
        return len(self.sizes) * len(self.rotations) * len(self.bottom_heights)

    @classmethod
    def from_dict(cls, class_name: str, cfg: Mapping[str, Any]) -> AnchorConfig:
        """From a preset table with ``sizes``, ``rotations``, ``bottom_heights``, thresholds."""
        try:
            config = cls(
                class_name=class_name,
                sizes=tuple(tuple(float(v) for v in s) for s in cfg["sizes"]),
                rotations=tuple(float(r) for r in cfg["rotations"]),
                bottom_heights=tuple(float(h) for h in cfg["bottom_heights"]),
                matched_threshold=float(cfg["matched_threshold"]),
                unmatched_threshold=float(cfg["unmatched_threshold"]),
                align_center=bool(cfg.get("align_center", False)),
            )
        except KeyError as err:
            raise ValueError(f"anchor preset of {class_name!r} lacks {err.args[0]!r}") from None
        if any(len(s) != 3 for s in config.sizes) or not config.sizes:
            raise ValueError(f"anchor preset of {class_name!r}: sizes must be [[dx, dy, dz], ...]")
        if config.unmatched_threshold > config.matched_threshold:
            raise ValueError(
                f"anchor preset of {class_name!r}: unmatched_threshold exceeds matched_threshold"
            )
        return config


def _centres(low: float, high: float, n: int, align_center: bool) -> torch.Tensor:
    if align_center or n == 1:
        step = (high - low) / n
        return low + step * (torch.arange(n, dtype=torch.float64) + 0.5)
    return torch.linspace(low, high, n, dtype=torch.float64)


def generate_anchors(
    configs: Sequence[AnchorConfig],
    *,
    point_cloud_range: Sequence[float],
    feature_map_size: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Anchors ``(ny, nx, A, 7)`` float32 and the class index ``(A,)`` int64 of each type."""
    ny, nx = (int(v) for v in feature_map_size)
    x0, y0, _z0, x1, y1, _z1 = (float(v) for v in point_cloud_range)
    per_class, class_of = [], []
    for index, cfg in enumerate(configs):
        xs = _centres(x0, x1, nx, cfg.align_center)
        ys = _centres(y0, y1, ny, cfg.align_center)
        types = []
        for dx, dy, dz in cfg.sizes:
            for rot in cfg.rotations:
                for bottom in cfg.bottom_heights:
                    types.append([dx, dy, dz, rot, bottom + dz / 2])
        t = torch.tensor(types, dtype=torch.float64)  # (T, 5)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")  # (ny, nx)
        shape = (ny, nx, t.shape[0])
        anchors = torch.stack(
            [
                grid_x[..., None].expand(shape),
                grid_y[..., None].expand(shape),
                t[:, 4].expand(shape),
                t[:, 0].expand(shape),
                t[:, 1].expand(shape),
                t[:, 2].expand(shape),
                t[:, 3].expand(shape),
            ],
            dim=-1,
        )
        per_class.append(anchors)
        class_of += [index] * t.shape[0]
    return torch.cat(per_class, dim=2).float(), torch.tensor(class_of, dtype=torch.int64)
