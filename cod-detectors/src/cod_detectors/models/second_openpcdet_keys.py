"""The explicit map from our SECOND's state-dict keys to OpenPCDet's ``SECONDNet`` keys.

OpenPCDet (``tools/cfgs/kitti_models/second.yaml``) names the learned parts ``backbone_3d``
(``VoxelBackBone8x``), ``backbone_2d`` (``BaseBEVBackbone``) and ``dense_head``
(``AnchorHeadSingle``); its ``MeanVFE`` and ``HeightCompression`` have no weights. Ours:

- ``backbone_3d.*`` keeps OpenPCDet's names (``conv_input``, ``conv1`` … ``conv4``,
  ``conv_out``); its 12 sparse-conv weights are KRSC ``(out, k, k, k, in)`` as in spconv ≥ 2.2
  (a spconv 1.x checkpoint holds RSCK ``(k, k, k, in, out)``: ``cod_core.weights`` converts);
- ``backbone_2d.blocks.{b}.{i}`` is ``backbone_2d.blocks.{b}.{i + 1}`` (OpenPCDet's blocks
  start with a ``ZeroPad2d``); ``backbone_2d.deblocks`` keep their names;
- ``head.*`` is ``dense_head.*``.

OpenPCDet's ``global_step`` buffer has no counterpart.
"""

from __future__ import annotations

import re

from torch import nn

from cod_detectors.models.detector_openpcdet_keys import anchor_head_class_keys, prefix_key_map

__all__ = ["OPENPCDET_ONLY_KEYS", "openpcdet_class_head_keys", "openpcdet_key_map"]

#: OpenPCDet state-dict keys with no counterpart in our model
OPENPCDET_ONLY_KEYS = ("global_step",)

_PREFIXES = (
    (re.compile(r"^backbone_3d\.(.*)$"), "backbone_3d.{0}"),
    (re.compile(r"^backbone_2d\.deblocks\.(.*)$"), "backbone_2d.deblocks.{0}"),
    (re.compile(r"^head\.(.*)$"), "dense_head.{0}"),
)


def openpcdet_key_map(model: nn.Module) -> dict[str, str]:
    """``{our key: OpenPCDet key}`` for every entry of a SECOND ``state_dict``.

    Raises:
        KeyError: a key the map does not cover (a model that is not this SECOND).
    """
    return prefix_key_map(model, _PREFIXES, detector="SECOND")


def openpcdet_class_head_keys(model: nn.Module) -> frozenset[str]:
    """Our keys whose shape follows the class count (the anchor head's convolutions)."""
    return anchor_head_class_keys(model)
