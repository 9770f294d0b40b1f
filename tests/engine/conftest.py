"""Fixtures of the engine tests: one small synthetic KITTI set (8 train, 2 val frames), run
configs over it, and a rename that fails (a publish cut short)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from cod_core.engine import load_run_config

SYNTHETIC_FRAMES = 10  # the generator's 80/20 split: 8 train, 2 val


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic KITTI dataset root, generated once per session."""
    pytest.importorskip("cod_datasets.synthetic")
    from cod_datasets.synthetic import write_synthetic_dataset

    root = tmp_path_factory.mktemp("engine-synthetic")
    write_synthetic_dataset(out_dir=root, format="kitti", frames=SYNTHETIC_FRAMES, seed=0)
    (root / "synthetic_meta.json").exists() or pytest.fail("generator wrote no meta")
    return root


@pytest.fixture
def run_config(synthetic_root: Path) -> Callable[..., dict]:
    """``run_config(*overrides, kind="lidar")``: the tiny config on the synthetic set, short."""

    def make(*overrides: str, kind: str = "lidar") -> dict:
        return load_run_config(
            "tiny",
            overrides=[
                f"model.kind={kind}",
                f"data.root='{synthetic_root}'",
                f"data.options.frames={SYNTHETIC_FRAMES}",
                "optimization.batch_size=2",
                "optimization.max_steps=6",
                "runtime.num_workers=0",
                "runtime.log_every=1",
                "eval.every_epochs=0",
                *overrides,
            ],
        )

    return make


@pytest.fixture
def fail_rename(monkeypatch: pytest.MonkeyPatch) -> Callable[[int], None]:
    """``fail_rename(at)``: the ``at``-th ``Path.rename`` from then on raises
    ``OSError("disk gone")`` (``monkeypatch.undo()`` ends it)."""

    def arm(at: int) -> None:
        real_rename, calls = Path.rename, []

        def rename(self: Path, target):
            calls.append(self.name)
            if len(calls) == at:
                raise OSError("disk gone")
            return real_rename(self, target)

        monkeypatch.setattr(Path, "rename", rename)

    return arm
