"""Weights from elsewhere: official RT-DETR and OpenPCDet checkpoints into COD's models.

Entry points:

- :func:`load_upstream_weights` ``(model, path_or_state_dict, *, source="auto",
  strict_shapes=False, spconv_layout="spconv2", upstream_compat=None) -> LoadReport``
- :func:`apply_init_specs` ``(model, ["image=PATH", "lidar=PATH"]) -> list[LoadReport]``
  (``cod train --init``) and :func:`merge_model_overrides` for the run config.
- :class:`LoadReport` (``loaded``, ``missing``, ``unexpected``, ``shape_mismatched``,
  ``reinitialized``, ``summary()``) and :class:`WeightsError` (one line, names the file).

Key maps: :mod:`.rtdetr_keys` (RT-DETR R18/R34/R50-vd and the PResNet-vd ImageNet
backbones) and ``cod_detectors.models.{pointpillars,second,pillarnet}_openpcdet_keys``.
"""

from .init_specs import (
    InitSpec,
    apply_init_specs,
    apply_run_init,
    merge_model_overrides,
    parse_init_spec,
)
from .loader import load_upstream_weights
from .report import LoadReport, ShapeMismatch, WeightsError
from .rtdetr_compat import UPSTREAM_COMPAT_OPTIONS, set_rtdetr_upstream_compat
from .spconv_layout import SPCONV_LAYOUTS, to_krsc

__all__ = [
    "SPCONV_LAYOUTS",
    "UPSTREAM_COMPAT_OPTIONS",
    "InitSpec",
    "LoadReport",
    "ShapeMismatch",
    "WeightsError",
    "apply_init_specs",
    "apply_run_init",
    "load_upstream_weights",
    "merge_model_overrides",
    "parse_init_spec",
    "set_rtdetr_upstream_compat",
    "to_krsc",
]
