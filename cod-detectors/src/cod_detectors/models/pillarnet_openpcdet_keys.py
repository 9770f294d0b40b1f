"""The explicit map from our PillarNet's state-dict keys to OpenPCDet's ``PillarNet`` keys.

OpenPCDet (``tools/cfgs/kitti_models/pillarnet.yaml``) names the parts ``vfe``
(``DynamicPillarVFESimple2D``), ``backbone_3d`` (``PillarBackBone8x``), ``backbone_2d``
(``BaseBEVBackboneV1``) and ``dense_head`` (``AnchorHeadSingle``); ours are ``encoder``,
``backbone``, ``neck`` and ``head``. The encoder and the sparse backbone keep OpenPCDet's layout
below the prefix; the neck differs:

- ``neck.lateral`` (1×1 transposed conv of ``x_conv4``) is ``backbone_2d.deblocks.0``;
- ``neck.top`` (convs on ``x_conv5``) is ``backbone_2d.blocks.1`` and ``neck.fuse`` (convs on
  the concatenation) is ``backbone_2d.blocks.0``: OpenPCDet's blocks start with a
  ``ZeroPad2d`` and are flat ``[pad, conv, bn, relu, conv, bn, relu, ...]``, so our conv ``i``
  (``.{i}.0``) is its ``.{3 i + 1}`` and our BN ``.{i}.1`` its ``.{3 i + 2}``;
- ``neck.top_up`` (2×2 stride-2 transposed conv) is ``backbone_2d.deblocks.1``.

OpenPCDet's ``global_step`` buffer has no counterpart. Sparse-conv weights are KRSC
``(out, k, k, in)`` on both sides (spconv ≥ 2.2). The first PFN layer's input columns are in
another order: see :func:`openpcdet_vfe_columns`, applied on load by
:func:`openpcdet_value_transforms`.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from torch import Tensor, nn

from cod_detectors.models.detector_openpcdet_keys import anchor_head_class_keys

__all__ = [
    "OPENPCDET_ONLY_KEYS",
    "openpcdet_class_head_keys",
    "openpcdet_key_map",
    "openpcdet_value_transforms",
    "openpcdet_vfe_columns",
]

#: OpenPCDet state-dict keys with no counterpart in our model
OPENPCDET_ONLY_KEYS = ("global_step",)

_PREFIXES = (
    (re.compile(r"^encoder\.(.*)$"), "vfe.{0}"),
    (re.compile(r"^backbone\.(.*)$"), "backbone_3d.{0}"),
    (re.compile(r"^neck\.lateral\.(.*)$"), "backbone_2d.deblocks.0.{0}"),
    (re.compile(r"^neck\.top_up\.(.*)$"), "backbone_2d.deblocks.1.{0}"),
    (re.compile(r"^head\.(.*)$"), "dense_head.{0}"),
)
_NECK_BLOCKS = re.compile(r"^neck\.(top|fuse)\.(\d+)\.([01])\.(.*)$")


def _openpcdet_key(key: str) -> str:
    match = _NECK_BLOCKS.match(key)
    if match:
        part, layer, role, rest = match.groups()
        block = 1 if part == "top" else 0
        index = 3 * int(layer) + 1 + int(role)  # after the ZeroPad2d: conv, bn, relu per layer
        return f"backbone_2d.blocks.{block}.{index}.{rest}"
    for pattern, template in _PREFIXES:
        match = pattern.match(key)
        if match:
            return template.format(*match.groups())
    raise KeyError(f"PillarNet key {key!r} has no OpenPCDet counterpart")


def openpcdet_key_map(model: nn.Module) -> dict[str, str]:
    """``{our key: OpenPCDet key}`` for every entry of a PillarNet's ``state_dict``.

    Raises:
        KeyError: a key the map does not cover (a model that is not this PillarNet).
    """
    return {key: _openpcdet_key(key) for key in model.state_dict()}


def openpcdet_vfe_columns(
    *, use_absolute_xyz: bool, use_cluster_xyz: bool, with_distance: bool, in_channels: int = 4
) -> list[int]:
    """For each input column of our first PFN layer, its column in OpenPCDet's.

    Ours: point features (``x, y, z, intensity``, or ``intensity`` only), centre offsets (3),
    [cluster offsets (3)], [distance]. OpenPCDet's ``DynamicPillarVFESimple2D``: centre offsets
    (3), point features, [distance]. So ``our_weight = their_weight[:, columns]``.

    Raises:
        ValueError: ``use_cluster_xyz``, which OpenPCDet's simple 2D encoder does not have.
    """
    if use_cluster_xyz:
        raise ValueError("OpenPCDet's DynamicPillarVFESimple2D has no cluster offsets")
    num_point = in_channels if use_absolute_xyz else in_channels - 3
    columns = [3 + i for i in range(num_point)] + [0, 1, 2]
    if with_distance:
        columns.append(3 + num_point)
    return columns


def openpcdet_class_head_keys(model: nn.Module) -> frozenset[str]:
    """Our keys whose shape follows the class count: the anchor head's convolutions (the
    ``kitti`` preset; OpenPCDet's KITTI PillarNet is anchor-based), none for a centre head."""
    if getattr(model, "dense_head", None) != "anchor":
        return frozenset()
    return anchor_head_class_keys(model)


def openpcdet_value_transforms(model: nn.Module) -> dict[str, Callable[[Tensor], Tensor]]:
    """``{our key: OpenPCDet tensor -> our tensor}`` where the layouts differ: the first PFN
    layer's weight ``(C_out, C_in)``, whose input columns :func:`openpcdet_vfe_columns` reorders.
    """
    encoder = model.encoder
    columns = openpcdet_vfe_columns(
        use_absolute_xyz=encoder.use_absolute_xyz,
        use_cluster_xyz=encoder.use_cluster_xyz,
        with_distance=encoder.with_distance,
        in_channels=encoder.in_channels,
    )

    def reorder(weight: Tensor) -> Tensor:
        if weight.ndim != 2 or weight.shape[1] != len(columns):
            return weight  # not this encoder's layout: left for the shape check to report
        return weight[:, columns]

    return {"encoder.pfn_layers.0.linear.weight": reorder}
