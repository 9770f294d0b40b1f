"""Inputs and outputs of the RT-DETR decoder: extra query groups and per-group predictions.

All boxes are normalized ``cxcywh`` in the input image (``[0, 1]``). ``L`` is the number of
decoder layers, ``B`` the batch size, ``C`` the number of classes, ``D`` the hidden width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

__all__ = [
    "EXTRA_QUERY_POLICIES",
    "DenoisingMeta",
    "ExtraQueries",
    "ExtraQueryError",
    "QueryGroupOutput",
    "RTDETROutput",
]

ExtraQueryPolicy = Literal["separate", "joint", "extra_sees_topk"]
EXTRA_QUERY_POLICIES: tuple[str, ...] = ("separate", "joint", "extra_sees_topk")


class ExtraQueryError(ValueError):
    """Extra queries passed to RT-DETR have the wrong shape, values or policy."""


@dataclass(kw_only=True)
class ExtraQueries:
    """Query groups supplied from outside the image branch (the COD hook).

    Attributes:
        boxes: ``(B, Q, 4)`` initial reference boxes, normalized cxcywh in the input image.
            Gradients flow into them unless the caller detaches them.
        content: ``(B, Q, D)`` initial content vectors (``D`` = the decoder hidden width).
        valid: ``(B, Q)`` bool, True for a real query, False for padding (variable counts per
            image); None means all valid. Padded queries are invisible to every other query.
        policy: self-attention between the groups. Denoising queries never see extra queries
            and are never seen by them, in every policy.
            - ``"separate"``: extra and top-k queries do not see each other; the top-k outputs
              are exactly those of a forward without extra queries.
            - ``"joint"``: extra and top-k queries attend to each other.
            - ``"extra_sees_topk"``: extra queries read the top-k ones, not the other way
              round (top-k outputs unchanged, as in "separate").
    """

    boxes: Tensor
    content: Tensor
    valid: Tensor | None = None
    policy: ExtraQueryPolicy = "separate"

    def validate(self, *, batch_size: int, hidden_dim: int) -> None:
        """Raise :class:`ExtraQueryError` unless shapes and values fit the batch and model."""
        if self.policy not in EXTRA_QUERY_POLICIES:
            raise ExtraQueryError(
                f"unknown extra-query policy {self.policy!r}; known: {', '.join(EXTRA_QUERY_POLICIES)}"
            )
        if self.boxes.ndim != 3 or self.boxes.shape[0] != batch_size or self.boxes.shape[2] != 4:
            raise ExtraQueryError(
                f"extra boxes must be (B={batch_size}, Q, 4), got {tuple(self.boxes.shape)}"
            )
        q = self.boxes.shape[1]
        if tuple(self.content.shape) != (batch_size, q, hidden_dim):
            raise ExtraQueryError(
                f"extra content must be (B={batch_size}, Q={q}, D={hidden_dim}), "
                f"got {tuple(self.content.shape)}"
            )
        if self.valid is not None and (
            tuple(self.valid.shape) != (batch_size, q) or self.valid.dtype != torch.bool
        ):
            raise ExtraQueryError(
                f"extra valid mask must be bool (B={batch_size}, Q={q}), got "
                f"{self.valid.dtype} {tuple(self.valid.shape)}"
            )
        boxes = self.boxes if self.valid is None else self.boxes[self.valid]
        if boxes.numel() and not torch.isfinite(boxes).all():
            raise ExtraQueryError("extra boxes contain NaN or inf")
        if boxes.numel() and (float(boxes.min()) < 0.0 or float(boxes.max()) > 1.0):
            raise ExtraQueryError("extra boxes must be normalized cxcywh in [0, 1]")


@dataclass(kw_only=True)
class QueryGroupOutput:
    """Predictions of one query group at every decoder layer.

    ``logits (L, B, Q, C)`` class logits (sigmoid scores), ``boxes (L, B, Q, 4)`` normalized
    cxcywh. The last layer (index -1) is the prediction used at inference. ``valid (B, Q)``
    marks real queries (None: all real).
    """

    logits: Tensor
    boxes: Tensor
    valid: Tensor | None = None

    @property
    def num_layers(self) -> int:
        return int(self.logits.shape[0])

    def layer(self, index: int) -> tuple[Tensor, Tensor]:
        """``(logits (B, Q, C), boxes (B, Q, 4))`` of one layer."""
        return self.logits[index], self.boxes[index]


@dataclass(kw_only=True)
class DenoisingMeta:
    """Layout of the denoising queries (placed first in the decoder's query sequence).

    ``num_groups`` groups of ``group_size = 2 * max_gt`` queries: the first ``max_gt`` of a
    group are positives (small noise), the next ``max_gt`` negatives (large noise).
    ``positive_index[b]`` holds, group-major, the positive query of each real object of image
    ``b`` (length ``num_objects_b * num_groups``); the matching target index is
    ``arange(num_objects_b)`` repeated ``num_groups`` times. ``has_objects`` is False for
    the padded groups of a batch without any object (distributed training runs them so every
    rank has the same graph; their losses weigh zero).
    """

    num_groups: int
    group_size: int
    num_queries: int
    positive_index: list[Tensor]
    has_objects: bool = True


@dataclass(kw_only=True)
class RTDETROutput:
    """Everything the model returns.

    Attributes:
        logits, boxes: last decoder layer of the top-k queries, ``(B, K, C)`` and ``(B, K, 4)``.
        decoder: the top-k queries at every layer, ``(L, B, K, ...)``.
        encoder: the encoder's top-k proposals (one "layer"), ``(1, B, K, ...)``.
        denoising, denoising_meta: denoising queries (training with targets only), else None.
        extra: the caller's extra queries at every layer, ``(L, B, Q, ...)``, in the caller's
            order, or None.
        extra_features: ``(B, Q, D)`` last-layer hidden states of the extra queries, or None.
        image_size: ``(H, W)`` of the input images in pixels.
    """

    logits: Tensor
    boxes: Tensor
    decoder: QueryGroupOutput
    encoder: QueryGroupOutput
    denoising: QueryGroupOutput | None
    denoising_meta: DenoisingMeta | None
    extra: QueryGroupOutput | None
    extra_features: Tensor | None
    image_size: tuple[int, int]
