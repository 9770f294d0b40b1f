"""From network outputs to detections in input-image pixels; no NMS.

RT-DETR's one-to-one matching makes duplicates rare, so detections are simply the top-k
(query, class) pairs by sigmoid score. Boxes come back as ``(x1, y1, x2, y2)`` in pixels of
the network input (the images given to the model); mapping them to original-image pixels is
the caller's job (undo the resize scale and padding offset).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from cod_core.mixed_precision import float32_region

from .box_ops import box_cxcywh_to_xyxy
from .outputs import QueryGroupOutput, RTDETROutput

__all__ = ["Detections2D", "RTDETRPostProcessor"]


@dataclass(kw_only=True)
class Detections2D:
    """One image: ``boxes (K, 4)`` xyxy input pixels, ``scores (K,)``, ``labels (K,)`` int64,
    ``query_index (K,)`` int64 the query each detection came from."""

    boxes: Tensor
    scores: Tensor
    labels: Tensor
    query_index: Tensor


class RTDETRPostProcessor:
    """``post(outputs) -> list[Detections2D]`` (top-k over queries × classes, sorted by score).

    ``num_top_queries`` caps K (300 as published); ``score_threshold`` drops lower scores.
    :meth:`extra` decodes the extra queries one detection per query, in the caller's order.
    """

    def __init__(self, *, num_top_queries: int = 300, score_threshold: float = 0.0) -> None:
        self.num_top_queries = num_top_queries
        self.score_threshold = score_threshold

    @staticmethod
    def _to_pixels(boxes: Tensor, image_size: tuple[int, int]) -> Tensor:
        h, w = image_size
        scale = boxes.new_tensor([w, h, w, h])
        return box_cxcywh_to_xyxy(boxes) * scale

    @torch.no_grad()
    @float32_region()
    def __call__(self, outputs: RTDETROutput) -> list[Detections2D]:
        logits, boxes = outputs.logits, outputs.boxes
        b, q, c = logits.shape
        k = min(self.num_top_queries, q * c)
        scores, flat = logits.sigmoid().flatten(1).topk(k, dim=1)
        labels = flat % c
        query = flat // c
        pixels = self._to_pixels(boxes, outputs.image_size)
        picked = pixels.gather(1, query.unsqueeze(-1).expand(-1, -1, 4))
        results = []
        for i in range(b):
            keep = scores[i] > self.score_threshold
            results.append(
                Detections2D(
                    boxes=picked[i][keep],
                    scores=scores[i][keep],
                    labels=labels[i][keep],
                    query_index=query[i][keep],
                )
            )
        return results

    @torch.no_grad()
    def extra(self, outputs: RTDETROutput) -> list[Detections2D]:
        """Extra queries of the last layer: per image all valid queries in caller order, the
        best class and its score (``query_index`` = position in the caller's sequence)."""
        group: QueryGroupOutput | None = outputs.extra
        if group is None:
            raise ValueError(
                "outputs carry no extra queries (forward was called without extra=...)"
            )
        logits, boxes = group.layer(-1)
        scores, labels = logits.sigmoid().max(-1)
        pixels = self._to_pixels(boxes, outputs.image_size)
        results = []
        for i in range(logits.shape[0]):
            index = torch.arange(logits.shape[1], device=logits.device)
            if group.valid is not None:
                index = index[group.valid[i]]
            results.append(
                Detections2D(
                    boxes=pixels[i, index],
                    scores=scores[i, index],
                    labels=labels[i, index],
                    query_index=index,
                )
            )
        return results
