"""A micro configuration of ``cod run``: a few frames and optimizer steps, the full code path."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from cod_core.benchmark import plan as plan_module

# the tests import their shared helpers (hand_scores) from this folder
sys.path.insert(0, str(Path(__file__).parent))

MICRO = plan_module.Budget(
    train_frames=4,
    val_frames=2,
    cod_steps=2,
    image_steps=2,
    lidar_steps=2,
    batch_size=2,
    gallery_frames=1,
)


@pytest.fixture
def micro_run(monkeypatch, tmp_path):
    """``--quick`` shrunk to MICRO, synthetic data cached under tmp_path; returns a runner
    ``run(*args) -> click Result`` of ``cod run``."""
    from click.testing import CliRunner

    from cod_core.cli.main import cli

    monkeypatch.setitem(plan_module.BUDGETS, "quick", MICRO)
    monkeypatch.setenv("COD_CACHE", str(tmp_path / "cache"))
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.setenv(var, "1")

    def run(*args: str):
        return CliRunner().invoke(cli, ["run", "--quick", *args], catch_exceptions=False)

    return run


@pytest.fixture
def run_to_training(micro_run, monkeypatch):
    """A runner ``run(*args) -> click Result`` of ``cod run`` that stops as Ctrl-C would when the
    predict stage starts (every training finished, nothing predicted)."""
    from cod_core.benchmark.stages import BenchmarkRun

    def interrupt(self, data):
        raise KeyboardInterrupt

    def run(*args: str):
        with monkeypatch.context() as patch:
            patch.setattr(BenchmarkRun, "stage_predict", interrupt)
            return micro_run(*args)

    return run
