"""The plugin module named by the ``cod`` entry point: it only registers, lazily."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from cod_core.plugins import DetectorSpec, hookimpl

PRESETS = {
    # Small grid for quick tests on the toy and synthetic data.
    "tiny": {"point_cloud_range": [0.0, -20.0, -3.0, 40.0, 20.0, 1.0], "cell_size": 0.25},
    # KITTI's usual front range.
    "kitti": {"point_cloud_range": [0.0, -40.0, -3.0, 70.4, 40.0, 1.0], "cell_size": 0.2},
}


def _build(preset: str, class_names: Sequence[str], **overrides: Any):
    from cod_plugin_example.bev_cluster import BevClusterDetector

    return BevClusterDetector(class_names=tuple(class_names), **{**PRESETS[preset], **overrides})


@hookimpl
def cod_register_detectors(register: Callable[[DetectorSpec], None]) -> None:
    """Register the ``bev-cluster`` detector."""
    register(
        DetectorSpec(
            name="bev-cluster",
            description="Non-learned: ground removal + BEV connected components + oriented boxes",
            presets=PRESETS,
            build=_build,
        )
    )
