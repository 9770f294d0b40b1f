"""LiDAR queries: which 3D boxes feed the image decoder, padded into a batch.

Per sample a :class:`SampleQueries` (``Q_b`` queries, each a 3D box with its score, label and
reference box, and where it came from); :func:`pad_queries` stacks them into
:class:`LidarQueries` ``(B, Q)`` with a ``valid`` mask. At inference every detection above
the score threshold is a query (:func:`inference_queries`); training queries come from
:mod:`~cod_core.fusion.assignment`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from cod_core.fusion.config import FusionConfig
from cod_core.fusion.reference import FILLER_BOX, reference_boxes
from cod_core.mixed_precision import float32_region
from cod_core.structures import Batch, Detections3D

__all__ = ["LidarQueries", "SampleQueries", "inference_queries", "pad_queries", "top_detections"]


@dataclass(kw_only=True, eq=False)
class SampleQueries:
    """One sample's queries (``Q`` rows).

    Attributes:
        boxes3d: (Q, 7) LiDAR frame.
        scores: (Q,) 3D score (1 for a ground-truth stand-in).
        labels: (Q,) int64 class of the 3D box.
        reference: (Q, 4) normalized cxcywh in the input image.
        valid: (Q,) bool, False where the box projects nowhere into the image.
        source: (Q,) int64 row of the sample's ``Detections3D`` the query came from, -1 for a
            jittered ground-truth box.
        target: (Q,) int64 index of the RT-DETR target (training) the query is supervised
            by, -1 for none (background, or inference).
    """

    boxes3d: Tensor
    scores: Tensor
    labels: Tensor
    reference: Tensor
    valid: Tensor
    source: Tensor
    target: Tensor

    def __len__(self) -> int:
        return int(self.boxes3d.shape[0])

    @classmethod
    def from_boxes(
        cls,
        *,
        boxes3d: Tensor,
        scores: Tensor,
        labels: Tensor,
        source: Tensor,
        target: Tensor,
        batch: Batch,
        index: int,
        config: FusionConfig,
    ) -> SampleQueries:
        """Queries of ``boxes3d`` with their reference boxes through ``calib_used``."""
        reference, valid = reference_boxes(
            boxes3d, batch, index, mode=config.reference_box, size=config.bottom_centre_size
        )
        return cls(
            boxes3d=boxes3d.detach().float(),
            scores=scores.detach().float(),
            labels=labels.to(torch.int64),
            reference=reference,
            valid=valid,
            source=source.to(torch.int64),
            target=target.to(torch.int64),
        )


@dataclass(kw_only=True, eq=False)
class LidarQueries:
    """A batch of queries padded to ``Q = max_b Q_b`` (at least 1).

    ``boxes3d (B, Q, 7)``, ``scores (B, Q)``, ``labels (B, Q)``, ``reference (B, Q, 4)``,
    ``valid (B, Q)`` (False for padding and for boxes that project nowhere), ``source`` and
    ``target`` ``(B, Q)`` as in :class:`SampleQueries` (-1 for padding), and the per-sample
    query lists themselves in ``samples``.
    """

    boxes3d: Tensor
    scores: Tensor
    labels: Tensor
    reference: Tensor
    valid: Tensor
    source: Tensor
    target: Tensor
    samples: list[SampleQueries]

    def extra_indices(self) -> list[tuple[Tensor, Tensor]]:
        """Per sample ``(query_index, target_index)`` of the supervised valid queries."""
        out = []
        for b in range(self.valid.shape[0]):
            rows = ((self.target[b] >= 0) & self.valid[b]).nonzero().flatten()
            out.append((rows, self.target[b, rows]))
        return out


def pad_queries(samples: list[SampleQueries], device: torch.device | str) -> LidarQueries:
    """Stack per-sample queries, padding with invalid rows (one at least, so shapes stay
    non-empty)."""
    b = len(samples)
    q = max([len(s) for s in samples] + [1])
    boxes3d = torch.zeros((b, q, 7), device=device)
    scores = torch.zeros((b, q), device=device)
    labels = torch.zeros((b, q), dtype=torch.int64, device=device)
    reference = torch.tensor(FILLER_BOX, device=device).repeat(b, q, 1)
    valid = torch.zeros((b, q), dtype=torch.bool, device=device)
    source = torch.full((b, q), -1, dtype=torch.int64, device=device)
    target = torch.full((b, q), -1, dtype=torch.int64, device=device)
    for i, s in enumerate(samples):
        n = len(s)
        boxes3d[i, :n] = s.boxes3d
        scores[i, :n] = s.scores
        labels[i, :n] = s.labels
        reference[i, :n] = s.reference
        valid[i, :n] = s.valid
        source[i, :n] = s.source
        target[i, :n] = s.target
    return LidarQueries(
        boxes3d=boxes3d,
        scores=scores,
        labels=labels,
        reference=reference,
        valid=valid,
        source=source,
        target=target,
        samples=samples,
    )


def top_detections(detections: Detections3D, *, threshold: float, limit: int) -> Tensor:
    """Rows of ``detections`` with score ≥ ``threshold``, highest first, at most ``limit``
    (ties keep the detector's order)."""
    rows = (detections.scores >= threshold).nonzero().flatten()
    order = torch.sort(detections.scores[rows], descending=True, stable=True).indices
    return rows[order][:limit]


@float32_region()  # the projection in float32 under autocast
def inference_queries(
    detections: list[Detections3D], batch: Batch, config: FusionConfig
) -> LidarQueries:
    """Every detection above ``config.score_threshold`` (at most ``max_lidar_queries``, highest
    scores first) becomes a query; targets are never read."""
    samples = []
    for index, det in enumerate(detections):
        rows = top_detections(det, threshold=config.score_threshold, limit=config.max_lidar_queries)
        samples.append(
            SampleQueries.from_boxes(
                boxes3d=det.boxes[rows],
                scores=det.scores[rows],
                labels=det.labels[rows],
                source=rows,
                target=torch.full_like(rows, -1),
                batch=batch,
                index=index,
                config=config,
            )
        )
    return pad_queries(samples, batch.device)
