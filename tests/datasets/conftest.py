"""Fixtures of the cod-datasets tests: small synthetic datasets generated once per session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def synthetic_kitti(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four synthetic KITTI-format frames (seed 7): three train, one val."""
    from cod_datasets.synthetic import write_synthetic_dataset

    return write_synthetic_dataset(
        out_dir=tmp_path_factory.mktemp("synth_kitti"),
        frames=4,
        seed=7,
        split={"train": 3, "val": 1},
    )


@pytest.fixture(scope="session")
def synthetic_dair(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synthetic DAIR-V2X-I frame (seed 3)."""
    from cod_datasets.synthetic import write_synthetic_dataset

    return write_synthetic_dataset(
        out_dir=tmp_path_factory.mktemp("synth_dair"),
        format="dair-v2x-i",
        frames=1,
        seed=3,
        split={"train": 1},
    )


@pytest.fixture
def kitti_copy(synthetic_kitti: Path, tmp_path: Path) -> Path:
    """A copy of :func:`synthetic_kitti` a test may change."""
    root = tmp_path / "k"
    shutil.copytree(synthetic_kitti, root)
    return root


@pytest.fixture
def dair_copy(synthetic_dair: Path, tmp_path: Path) -> Path:
    """A copy of :func:`synthetic_dair` a test may change."""
    root = tmp_path / "d"
    shutil.copytree(synthetic_dair, root)
    return root
