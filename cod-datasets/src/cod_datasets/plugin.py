"""The ``cod`` entry point of cod-datasets: the ``kitti``, ``dair-v2x-i`` and ``synthetic`` datasets
and the ``cod data`` commands. Imports stay light here; the adapters load when a dataset is built.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any


def _build_kitti(
    root: str | os.PathLike[str], split: str = "train", **options: Any
) -> Sequence[Any]:
    from cod_datasets.kitti import build_kitti

    return build_kitti(root, split, **options)


def _build_dair(
    root: str | os.PathLike[str], split: str = "train", **options: Any
) -> Sequence[Any]:
    from cod_datasets.dair import build_dair

    return build_dair(root, split, **options)


def _build_synthetic(
    root: str | os.PathLike[str], split: str = "train", **options: Any
) -> Sequence[Any]:
    from cod_datasets.synthetic.dataset import build_synthetic

    return build_synthetic(root, split, **options)


def cod_register_datasets(register: Callable[[Any], None]) -> None:
    """Register the built-in dataset adapters."""
    from cod_core.plugins.specs import DatasetSpec

    register(
        DatasetSpec(
            name="kitti",
            description="KITTI 3D object detection (velodyne, image_2, calib, label_2)",
            build=_build_kitti,
            splits=("train", "val", "trainval", "all", "test"),
        )
    )
    register(
        DatasetSpec(
            name="dair-v2x-i",
            description="DAIR-V2X-I single-infrastructure-side (PCD, JPEG, JSON)",
            build=_build_dair,
            splits=("train", "val", "test", "all"),
        )
    )
    register(
        DatasetSpec(
            name="synthetic",
            description="Synthetic street scenes written as KITTI (or DAIR) files on first use",
            build=_build_synthetic,
            splits=("train", "val"),
        )
    )


def cod_register_commands(cli: Any) -> None:
    """Add ``cod data synth|show|stats``."""
    from cod_datasets.cli import data

    cli.add_command(data)
