"""The joint loss: the 3D detector's losses + α × the image losses (the paper's eq. 6).

Image losses come from :class:`~cod_core.rtdetr.RTDETRCriterion` with the LiDAR queries'
assignment given (query ``i`` ↔ its object's target; no image-side matching); with
``topk_matching="unclaimed"`` the top-k queries are matched only to the objects no LiDAR
query claimed. Keys: ``lidar/<detector key>`` and ``image/<criterion key>``; the total is
their sum.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cod_core.fusion.queries import LidarQueries
from cod_core.rtdetr.criterion import RTDETRCriterion
from cod_core.rtdetr.outputs import RTDETROutput
from cod_core.rtdetr.targets import DetectionTarget

__all__ = ["image_losses", "joint_losses", "unclaimed_targets"]


def unclaimed_targets(
    targets: list[DetectionTarget], queries: LidarQueries
) -> list[DetectionTarget]:
    """Per sample the targets that no valid LiDAR query is assigned to."""
    out = []
    for b, target in enumerate(targets):
        claimed = torch.zeros(len(target), dtype=torch.bool, device=target.labels.device)
        _rows, assigned = queries.extra_indices()[b]
        claimed[assigned] = True
        keep = ~claimed
        out.append(
            DetectionTarget(
                boxes=target.boxes[keep],
                labels=target.labels[keep],
                annotation_index=None
                if target.annotation_index is None
                else target.annotation_index[keep],
            )
        )
    return out


def image_losses(
    criterion: RTDETRCriterion,
    outputs: RTDETROutput,
    targets: list[DetectionTarget],
    queries: LidarQueries,
    *,
    topk_matching: str = "all",
) -> dict[str, Tensor]:
    """The criterion's losses with the LiDAR queries' own assignment."""
    topk = unclaimed_targets(targets, queries) if topk_matching == "unclaimed" else None
    return criterion(outputs, targets, extra_indices=queries.extra_indices(), topk_targets=topk)


def joint_losses(
    lidar: dict[str, Tensor], image: dict[str, Tensor], *, alpha: float
) -> dict[str, Tensor]:
    """``{"lidar/<k>": lidar[k]} ∪ {"image/<k>": alpha · image[k]}``."""
    out = {f"lidar/{k}": v for k, v in lidar.items()}
    out.update({f"image/{k}": alpha * v for k, v in image.items()})
    return out
