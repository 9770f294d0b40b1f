"""The explicit map from our RT-DETR's state-dict keys to upstream RT-DETR's
(lyuwenyu/RT-DETR ``rtdetr_pytorch``: ``PResNet``, ``HybridEncoder``, ``RTDETRTransformer``).

Below ``backbone.``, ``encoder.`` and ``decoder.`` (the same three parts on both sides):

- backbone: our ``stem.{i}`` is ``conv1.conv1_{i + 1}``; ``stages.{s}.{b}`` is
  ``res_layers.{s}.blocks.{b}``; a stride-2 projection shortcut ``short.1`` (after the
  average pool) is ``short.conv``;
- encoder: an AIFI layer ``encoder.{i}.{j}`` is ``encoder.{i}.layers.{j}``; the rest keeps
  its names;
- decoder: ``input_proj.{i}.0`` / ``.1`` are ``input_proj.{i}.conv`` / ``.norm``; the query
  selection's ``enc_output``, ``enc_score_head``, ``enc_bbox_head`` sit directly in the
  decoder upstream; ``layers`` is ``decoder.layers``; ``score_heads`` / ``bbox_heads`` are
  ``dec_score_head`` / ``dec_bbox_head``; ``denoising_class_embed`` and ``query_pos_head`` keep
  their names.

The ImageNet backbone files (``ResNet18_vd_pretrained_from_paddle.pth``) hold the backbone's
keys without the ``backbone.`` prefix. Upstream's position embedding and anchors are not in its
state dict, nor are ours.
"""

from __future__ import annotations

import re

from torch import nn

__all__ = ["rtdetr_class_head_keys", "rtdetr_key_map"]

_RULES: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^backbone\.stem\.(\d+)\.(.*)$"), "backbone.conv1.conv1_{i1}.{1}"),
    (
        re.compile(r"^backbone\.stages\.(\d+)\.(\d+)\.short\.1\.(.*)$"),
        "backbone.res_layers.{0}.blocks.{1}.short.conv.{2}",
    ),
    (
        re.compile(r"^backbone\.stages\.(\d+)\.(\d+)\.(.*)$"),
        "backbone.res_layers.{0}.blocks.{1}.{2}",
    ),
    (re.compile(r"^encoder\.encoder\.(\d+)\.(\d+)\.(.*)$"), "encoder.encoder.{0}.layers.{1}.{2}"),
    (re.compile(r"^encoder\.(.*)$"), "encoder.{0}"),
    (re.compile(r"^decoder\.input_proj\.(\d+)\.0\.(.*)$"), "decoder.input_proj.{0}.conv.{1}"),
    (re.compile(r"^decoder\.input_proj\.(\d+)\.1\.(.*)$"), "decoder.input_proj.{0}.norm.{1}"),
    (re.compile(r"^decoder\.query_selection\.(.*)$"), "decoder.{0}"),
    (re.compile(r"^decoder\.layers\.(.*)$"), "decoder.decoder.layers.{0}"),
    (re.compile(r"^decoder\.score_heads\.(.*)$"), "decoder.dec_score_head.{0}"),
    (re.compile(r"^decoder\.bbox_heads\.(.*)$"), "decoder.dec_bbox_head.{0}"),
    (re.compile(r"^decoder\.((?:denoising_class_embed|query_pos_head)\..*)$"), "decoder.{0}"),
)


def _upstream_key(key: str) -> str:
    for pattern, template in _RULES:
        match = pattern.match(key)
        if match:
            groups = match.groups()
            extra = {"i1": int(groups[0]) + 1} if "{i1}" in template else {}
            return template.format(*groups, **extra)
    raise KeyError(f"RT-DETR key {key!r} has no upstream counterpart")


def rtdetr_key_map(model: nn.Module, *, prefix: str = "") -> dict[str, str]:
    """``{our key: upstream key}`` for every entry of ``model.state_dict()``.

    ``model`` is an RT-DETR (keys ``backbone.*``, ``encoder.*``, ``decoder.*``) or, with
    ``prefix="backbone."``, its backbone alone: the keys are then the backbone's own, and so
    are the upstream keys (as in the ImageNet backbone files).

    Raises:
        KeyError: a key the map does not cover (a model that is not our RT-DETR).
    """
    mapping = {}
    for key in model.state_dict():
        upstream = _upstream_key(prefix + key)
        if not upstream.startswith(prefix):
            raise KeyError(f"RT-DETR key {prefix + key!r} maps outside {prefix!r}")
        mapping[key] = upstream[len(prefix) :]
    return mapping


def rtdetr_class_head_keys(model: nn.Module) -> frozenset[str]:
    """Our keys whose shape follows the class count: the encoder's and every decoder layer's
    score head (``(C, D)`` and ``(C,)``) and the denoising label embedding (``(C + 1, D)``)."""
    heads = ("decoder.query_selection.enc_score_head.", "decoder.score_heads.")
    return frozenset(
        k
        for k in model.state_dict()
        if k.startswith(heads) or k.startswith("decoder.denoising_class_embed.")
    )
