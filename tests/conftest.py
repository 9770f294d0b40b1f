"""Shared pytest fixtures for the whole COD test suite."""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _shared_dir() -> Path | None:
    env = os.environ.get("COD_SHARED_DIR")
    candidate = Path(env) if env else REPO_ROOT.parent / "shared"
    return candidate if (candidate / "DESIGN.md").is_file() else None


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The read-only ``shared/`` folder beside the repository (real frames and fixtures).

    Tests that need it are skipped, with the path that was looked for, when it is absent.
    """
    found = _shared_dir()
    if found is None:
        pytest.skip(
            f"shared data folder not found at {REPO_ROOT.parent / 'shared'} (set COD_SHARED_DIR)"
        )
    return found


@pytest.fixture(scope="session")
def kitti_samples(shared_dir: Path) -> Path:
    """``shared/data/kitti_samples`` — six real KITTI training frames (000000–000005)."""
    return shared_dir / "data" / "kitti_samples"


@pytest.fixture(scope="session")
def dair_samples(shared_dir: Path) -> Path:
    """``shared/data/dair_v2x_i_samples/infrastructure-side`` — one real DAIR-V2X frame."""
    return shared_dir / "data" / "dair_v2x_i_samples" / "infrastructure-side"


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread() -> Iterator[None]:
    """Tests run torch on one intra-op thread: on a 2-core CI machine more threads only contend
    (the sparse convolution's scatter-add ran up to 20x slower with two). No-op without torch
    (the cod-eval-only environment)."""
    if importlib.util.find_spec("torch") is None:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
