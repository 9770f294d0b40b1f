"""What the OpenPCDet key maps of our detectors share.

- OpenPCDet's ``BaseBEVBackbone`` blocks start with a ``ZeroPad2d``: its block layer
  ``i + 1`` is our ``i`` (:func:`bev_block_key`).
- The sparse-convolution weights, which OpenPCDet checkpoints may hold in another spconv
  layout (:func:`sparse_conv_weight_keys`; ours are KRSC ``(out, *kernel, in)``).
- The anchor head's convolutions, whose output channels follow the class count (2 rotations
  per class): :func:`anchor_head_class_keys`.
- A key map from BEV blocks plus prefix rules (:func:`prefix_key_map`), which the PointPillars
  and SECOND maps are.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from torch import nn

from cod_detectors.ops.sparse.modules import SparseModule

__all__ = [
    "anchor_head_class_keys",
    "bev_block_key",
    "prefix_key_map",
    "sparse_conv_weight_keys",
]

_BEV_BLOCK = re.compile(r"^backbone_2d\.blocks\.(\d+)\.(\d+)\.(.*)$")


def bev_block_key(key: str) -> str | None:
    """OpenPCDet's name of our ``backbone_2d.blocks.{b}.{i}.*`` key, else None."""
    match = _BEV_BLOCK.match(key)
    if match is None:
        return None
    block, layer, rest = match.groups()
    return f"backbone_2d.blocks.{block}.{int(layer) + 1}.{rest}"


def sparse_conv_weight_keys(model: nn.Module) -> frozenset[str]:
    """Our state-dict keys of sparse-convolution weights (KRSC ``(out, *kernel, in)``)."""
    keys = set()
    for name, module in model.named_modules():
        weight = getattr(module, "weight", None)
        if isinstance(module, SparseModule) and isinstance(weight, nn.Parameter):
            keys.add(f"{name}.weight" if name else "weight")
    return frozenset(keys)


def anchor_head_class_keys(model: nn.Module, *, prefix: str = "head.") -> frozenset[str]:
    """Our anchor-head keys whose shape follows the class count (``conv_cls``, ``conv_box``,
    ``conv_dir_cls``: channels per anchor × 2 rotations × classes)."""
    convs = ("conv_cls.", "conv_box.", "conv_dir_cls.")
    return frozenset(
        k for k in model.state_dict() if k.startswith(prefix) and k[len(prefix) :].startswith(convs)
    )


PrefixRule = tuple[re.Pattern[str], str]


def prefix_key_map(
    model: nn.Module, prefixes: Sequence[PrefixRule], *, detector: str
) -> dict[str, str]:
    """``{our key: OpenPCDet key}`` for every entry of ``model.state_dict()``: BEV blocks by
    :func:`bev_block_key`, every other key by the first ``(pattern, template)`` rule that
    matches it (``template.format(*match.groups())``).

    Raises:
        KeyError: a key no rule covers (a model that is not this ``detector``).
    """

    def openpcdet_key(key: str) -> str:
        block = bev_block_key(key)
        if block is not None:
            return block
        for pattern, template in prefixes:
            match = pattern.match(key)
            if match:
                return template.format(*match.groups())
        raise KeyError(f"{detector} key {key!r} has no OpenPCDet counterpart")

    return {key: openpcdet_key(key) for key in model.state_dict()}
