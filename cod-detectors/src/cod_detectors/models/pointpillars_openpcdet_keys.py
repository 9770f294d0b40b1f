"""The explicit map from our PointPillars' state-dict keys to OpenPCDet's ``PointPillar`` keys.

OpenPCDet (``tools/cfgs/kitti_models/pointpillar.yaml``) names the learned parts ``vfe``
(``PillarVFE``), ``backbone_2d`` (``BaseBEVBackbone``) and ``dense_head``
(``AnchorHeadSingle``); ours are ``vfe``, ``backbone_2d`` and ``head``:

- ``vfe.layers.{i}`` is ``vfe.pfn_layers.{i}``; the PFN input columns are in the same order
  on both sides (point features, offsets to the pillar mean, offsets to the pillar centre);
- ``backbone_2d.blocks.{b}.{i}`` is ``backbone_2d.blocks.{b}.{i + 1}`` (OpenPCDet's blocks
  start with a ``ZeroPad2d``); ``backbone_2d.deblocks`` keep their names;
- ``head.*`` is ``dense_head.*``.

OpenPCDet's ``global_step`` buffer has no counterpart; anchors are in neither state dict.
"""

from __future__ import annotations

import re

from torch import nn

from cod_detectors.models.detector_openpcdet_keys import anchor_head_class_keys, prefix_key_map

__all__ = ["OPENPCDET_ONLY_KEYS", "openpcdet_class_head_keys", "openpcdet_key_map"]

#: OpenPCDet state-dict keys with no counterpart in our model
OPENPCDET_ONLY_KEYS = ("global_step",)

_PREFIXES = (
    (re.compile(r"^vfe\.layers\.(.*)$"), "vfe.pfn_layers.{0}"),
    (re.compile(r"^backbone_2d\.deblocks\.(.*)$"), "backbone_2d.deblocks.{0}"),
    (re.compile(r"^head\.(.*)$"), "dense_head.{0}"),
)


def openpcdet_key_map(model: nn.Module) -> dict[str, str]:
    """``{our key: OpenPCDet key}`` for every entry of a PointPillars ``state_dict``.

    Raises:
        KeyError: a key the map does not cover (a model that is not this PointPillars).
    """
    return prefix_key_map(model, _PREFIXES, detector="PointPillars")


def openpcdet_class_head_keys(model: nn.Module) -> frozenset[str]:
    """Our keys whose shape follows the class count (the anchor head's convolutions)."""
    return anchor_head_class_keys(model)
