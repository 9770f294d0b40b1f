"""RT-DETR decoder: query selection, denoising, deformable decoder layers with iterative box
refinement, a class and box head per layer, and the extra-query hook for COD.

Query sequence inside the decoder: ``[denoising (training with targets) | top-k | extra]``;
the self-attention mask is built by :func:`~.attention_mask.build_self_attention_mask`.
Boxes are normalized cxcywh in the input image.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cod_core.mixed_precision import as_float32

from .attention_mask import build_self_attention_mask
from .box_ops import inverse_sigmoid
from .deformable_attention import MSDeformableAttention
from .denoising import build_denoising_queries
from .distributed import is_distributed
from .mlp import MLP
from .outputs import ExtraQueries, QueryGroupOutput, RTDETROutput
from .query_selection import QuerySelection, prior_prob_bias
from .targets import DetectionTarget

__all__ = ["RTDETRDecoder", "TransformerDecoderLayer"]

_PADDED_EXTRA_BOX = (0.5, 0.5, 0.1, 0.1)


def _additive_mask(mask: Tensor | None, *, heads: int, dtype: torch.dtype) -> Tensor | None:
    """The bool "may not attend" mask as nn.MultiheadAttention's additive float mask (0 or
    -inf; a float mask runs about twice as fast on CPU as a bool one), ``(N, N)`` or, from a
    batched ``(B, N, N)`` mask, ``(B * heads, N, N)``; None when nothing is masked (then the
    attention takes its unmasked fast path)."""
    if mask is None or not bool(mask.any()):
        return None
    if mask.ndim == 3:
        mask = mask.repeat_interleave(heads, dim=0)
    return torch.zeros(mask.shape, dtype=dtype, device=mask.device).masked_fill_(
        mask, float("-inf")
    )


class TransformerDecoderLayer(nn.Module):
    """Post-norm layer: self-attention, multi-scale deformable cross-attention, ReLU FFN.

    ``forward(tgt (B, N, D), reference (B, N, 1, 4), memory (B, S, D), spatial_shapes,
    attn_mask (N, N) | (B * heads, N, N) | None, query_pos (B, N, D)) -> (B, N, D)``.
    """

    def __init__(
        self,
        *,
        d_model: int,
        nhead: int,
        dim_feedforward: int,
        dropout: float = 0.0,
        num_levels: int = 3,
        num_points: int = 4,
    ) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.cross_attn = MSDeformableAttention(
            embed_dim=d_model, num_heads=nhead, num_levels=num_levels, num_points=num_points
        )
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.dropout3 = nn.Dropout(dropout)
        self.dropout4 = nn.Dropout(dropout)

    def forward(
        self,
        tgt: Tensor,
        reference: Tensor,
        memory: Tensor,
        spatial_shapes: list[tuple[int, int]],
        attn_mask: Tensor | None,
        query_pos: Tensor,
    ) -> Tensor:
        q = k = tgt + query_pos
        attended, _ = self.self_attn(q, k, value=tgt, attn_mask=attn_mask, need_weights=False)
        tgt = self.norm1(tgt + self.dropout1(attended))
        cross = self.cross_attn(tgt + query_pos, reference, memory, spatial_shapes)
        tgt = self.norm2(tgt + self.dropout2(cross))
        ffn = self.linear2(self.dropout3(F.relu(self.linear1(tgt))))
        return self.norm3(tgt + self.dropout4(ffn))


class RTDETRDecoder(nn.Module):
    """The RT-DETR transformer head (RT-DETR's ``RTDETRTransformer``).

    Args:
        num_classes: number of object classes (sigmoid scores, no background class).
        in_channels: channels of the encoder levels (``[256, 256, 256]``).
        hidden_dim: decoder width ``D`` (256).
        num_queries: top-k queries selected from the encoder (300).
        num_layers: decoder layers (3 for R18, 4 for R34, 6 for R50, as published).
        nhead, dim_feedforward, dropout: per layer (8, 1024, 0.0).
        num_points: deformable sampling points per head and level (4).
        num_denoising, label_noise_ratio, box_noise_scale: contrastive denoising (100, 0.5, 1.0).
        anchor_grid_size, anchor_eps: query-selection anchors (0.05, 0.01).
        topk_invalid_anchors: upstream RT-DETR's top-k (invalid anchors not masked, ``+inf``
            box logit), for its weights; default False.

    ``forward(feats, targets=None, extra=None) -> RTDETROutput`` (see :class:`RTDETROutput`).
    Denoising queries are added only in training mode and only when ``targets`` are given
    (for a batch without objects, only under torch.distributed: see ``pad_empty_denoising``).
    """

    def __init__(
        self,
        *,
        num_classes: int,
        in_channels: Sequence[int] = (256, 256, 256),
        hidden_dim: int = 256,
        num_queries: int = 300,
        num_layers: int = 6,
        nhead: int = 8,
        dim_feedforward: int = 1024,
        dropout: float = 0.0,
        num_points: int = 4,
        num_denoising: int = 100,
        label_noise_ratio: float = 0.5,
        box_noise_scale: float = 1.0,
        anchor_grid_size: float = 0.05,
        anchor_eps: float = 0.01,
        topk_invalid_anchors: bool = False,
    ) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.hidden_dim = hidden_dim
        self.nhead = nhead
        self.num_levels = len(in_channels)
        self.num_denoising = num_denoising
        self.label_noise_ratio = label_noise_ratio
        self.box_noise_scale = box_noise_scale
        #: denoising on a batch without objects: None = only under torch.distributed (padded,
        #: zero-weighted, same graph on every rank); True / False to force.
        self.pad_empty_denoising: bool | None = None
        self.input_proj = nn.ModuleList(
            nn.Sequential(nn.Conv2d(c, hidden_dim, 1, bias=False), nn.BatchNorm2d(hidden_dim))
            for c in in_channels
        )
        self.query_selection = QuerySelection(
            hidden_dim=hidden_dim,
            num_classes=num_classes,
            num_queries=num_queries,
            grid_size=anchor_grid_size,
            eps=anchor_eps,
            topk_invalid_anchors=topk_invalid_anchors,
        )
        self.denoising_class_embed = (
            nn.Embedding(num_classes + 1, hidden_dim, padding_idx=num_classes)
            if num_denoising > 0
            else None
        )
        self.layers = nn.ModuleList(
            TransformerDecoderLayer(
                d_model=hidden_dim,
                nhead=nhead,
                dim_feedforward=dim_feedforward,
                dropout=dropout,
                num_levels=self.num_levels,
                num_points=num_points,
            )
            for _ in range(num_layers)
        )
        self.query_pos_head = MLP(
            input_dim=4, hidden_dim=2 * hidden_dim, output_dim=hidden_dim, num_layers=2
        )
        self.score_heads = nn.ModuleList(
            nn.Linear(hidden_dim, num_classes) for _ in range(num_layers)
        )
        self.bbox_heads = nn.ModuleList(
            MLP(input_dim=hidden_dim, hidden_dim=hidden_dim, output_dim=4, num_layers=3)
            for _ in range(num_layers)
        )
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        for score, box in zip(self.score_heads, self.bbox_heads):
            nn.init.constant_(score.bias, prior_prob_bias(0.01))
            nn.init.zeros_(box.layers[-1].weight)
            nn.init.zeros_(box.layers[-1].bias)
        for layer in self.query_pos_head.layers:
            nn.init.xavier_uniform_(layer.weight)

    def _flatten_memory(self, feats: list[Tensor]) -> tuple[Tensor, list[tuple[int, int]]]:
        if len(feats) != self.num_levels:
            raise ValueError(f"decoder expects {self.num_levels} feature levels, got {len(feats)}")
        flat, shapes = [], []
        for proj, feat in zip(self.input_proj, feats):
            x = proj(feat)
            shapes.append((int(x.shape[2]), int(x.shape[3])))
            flat.append(x.flatten(2).transpose(1, 2))
        return torch.cat(flat, dim=1), shapes

    def forward(
        self,
        feats: list[Tensor],
        targets: list[DetectionTarget] | None = None,
        extra: ExtraQueries | None = None,
        image_size: tuple[int, int] = (0, 0),
    ) -> RTDETROutput:
        memory, shapes = self._flatten_memory(feats)
        b = memory.shape[0]
        selected = self.query_selection(memory, shapes)
        num_topk = selected.content.shape[1]

        contents = [selected.content]
        references = [selected.reference_logits]
        denoising = None
        if self.training and targets is not None and self.denoising_class_embed is not None:
            denoising = build_denoising_queries(
                targets,
                num_classes=self.num_classes,
                class_embed=self.denoising_class_embed,
                num_denoising=self.num_denoising,
                label_noise_ratio=self.label_noise_ratio,
                box_noise_scale=self.box_noise_scale,
                pad_empty=self.pad_empty_denoising
                if self.pad_empty_denoising is not None
                else is_distributed(),
            )
        num_dn = 0 if denoising is None else denoising.meta.num_queries
        if denoising is not None:
            contents.insert(0, denoising.content)
            references.insert(0, denoising.reference_logits)

        num_extra = 0
        extra_valid = None
        if extra is not None:
            extra.validate(batch_size=b, hidden_dim=self.hidden_dim)
            num_extra = extra.boxes.shape[1]
            extra_valid = extra.valid
            # reference boxes stay (at least) float32 under autocast: bfloat16 rounds a
            # normalized coordinate near 1 to steps of 1/256 (5 px of a KITTI image)
            boxes = extra.boxes.to(torch.promote_types(memory.dtype, torch.float32))
            if extra_valid is not None:
                filler = boxes.new_tensor(_PADDED_EXTRA_BOX).expand_as(boxes)
                boxes = torch.where(extra_valid[..., None], boxes, filler)
            contents.append(extra.content.to(memory.dtype))
            references.append(inverse_sigmoid(boxes))

        mask = build_self_attention_mask(
            num_denoising=num_dn,
            denoising_group_size=0 if denoising is None else denoising.meta.group_size,
            num_topk=num_topk,
            num_extra=num_extra,
            extra_valid=extra_valid,
            policy="separate" if extra is None else extra.policy,
            device=memory.device,
        )
        mask = _additive_mask(mask, heads=self.nhead, dtype=memory.dtype)

        hidden, all_logits, all_boxes = self._run_layers(
            torch.cat(contents, dim=1), torch.cat(references, dim=1), memory, shapes, mask
        )
        splits = [num_dn, num_topk, num_extra]
        dn_logits, topk_logits, extra_logits = all_logits.split(splits, dim=2)
        dn_boxes, topk_boxes, extra_boxes = all_boxes.split(splits, dim=2)
        return RTDETROutput(
            logits=topk_logits[-1],
            boxes=topk_boxes[-1],
            decoder=QueryGroupOutput(logits=topk_logits, boxes=topk_boxes),
            encoder=QueryGroupOutput(logits=selected.logits[None], boxes=selected.boxes[None]),
            denoising=None
            if denoising is None
            else QueryGroupOutput(logits=dn_logits, boxes=dn_boxes),
            denoising_meta=None if denoising is None else denoising.meta,
            extra=None
            if extra is None
            else QueryGroupOutput(logits=extra_logits, boxes=extra_boxes, valid=extra_valid),
            extra_features=None if extra is None else hidden[:, num_dn + num_topk :],
            image_size=image_size,
        )

    def _run_layers(
        self,
        tgt: Tensor,
        reference_logits: Tensor,
        memory: Tensor,
        shapes: list[tuple[int, int]],
        mask: Tensor | None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Iterative refinement; returns last hidden ``(B, N, D)``, logits ``(L, B, N, C)``,
        boxes ``(L, B, N, 4)``.

        Each layer predicts a logit-space delta on its (detached, in training) input reference.
        In training, the box reported for layer ``i > 0`` adds that delta to the previous
        layer's un-detached box, so the box loss also trains the previous layer
        (RT-DETR/DINO's "look forward twice").
        """
        reference = reference_logits.sigmoid()
        previous: Tensor | None = None
        logits_per_layer, boxes_per_layer = [], []
        for i, layer in enumerate(self.layers):
            query_pos = self.query_pos_head(reference)
            tgt = layer(tgt, reference.unsqueeze(2), memory, shapes, mask, query_pos)
            delta = as_float32(self.bbox_heads[i](tgt))  # refinement in float32 (autocast)
            refined = (delta + inverse_sigmoid(reference)).sigmoid()
            if self.training and previous is not None:
                boxes_per_layer.append((delta + inverse_sigmoid(previous)).sigmoid())
            else:
                boxes_per_layer.append(refined)
            logits_per_layer.append(as_float32(self.score_heads[i](tgt)))
            previous = refined
            reference = refined.detach() if self.training else refined
        return tgt, torch.stack(logits_per_layer), torch.stack(boxes_per_layer)
