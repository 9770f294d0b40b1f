"""The shared frame of the centre-based detectors (CenterPoint, PillarNet).

A subclass builds its encoder and backbones and a :class:`CenterHead` as ``self.head``, and
implements :meth:`CenterDetector3D.bev_features`; this class does the rest of the Detector3D
contract (cod_core.detector):

- ``batch.points``: B tensors (N_i, 4) in the LiDAR frame (x, y, z, intensity);
- losses whenever ``batch.targets`` is given, in training and in eval mode (a validation
  loss), objects labelled -1 not being targets; detections always (decoded, after the head's
  peak extraction / NMS, detached, LiDAR frame); a sample without any point in range gets none.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import torch
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.structures.batch import Batch
from cod_detectors.models.center_head import CenterHead, center_detector_output

__all__ = ["CenterDetector3D"]


class CenterDetector3D(nn.Module, abc.ABC):
    """Base of the centre-based detectors; ``model_name`` names them in error messages."""

    model_name = "center-detector"
    head: CenterHead

    @abc.abstractmethod
    def bev_features(self, points: Sequence[torch.Tensor]) -> tuple[torch.Tensor, list[bool]]:
        """B clouds ``(N_i, 4)`` → BEV features ``(B, C, H, W)`` on the head's map and, per
        sample, whether any voxel or pillar was occupied."""

    def forward(self, batch: Batch) -> Detector3DOutput:
        device = self.head.code_weights.device
        points = [self._check_points(p, i).to(device) for i, p in enumerate(batch.points)]
        features, occupied = self.bev_features(points)
        targets = batch.complete_targets(self.model_name)  # raises when only some are labelled
        decode = batch.needs_detections or not self.training
        return center_detector_output(self.head, features, targets, occupied, decode=decode)

    def _check_points(self, points: torch.Tensor, index: int) -> torch.Tensor:
        if not isinstance(points, torch.Tensor) or points.dim() != 2 or points.shape[1] != 4:
            shape = tuple(points.shape) if isinstance(points, torch.Tensor) else type(points)
            raise ValueError(
                f"{self.model_name}: batch.points[{index}] must be (N, 4), got {shape}"
            )
        return points.float()
