"""Fixtures of the cod-datasets tests: small synthetic datasets generated once per session."""

from __future__ import annotations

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
