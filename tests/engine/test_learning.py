"""A short ``cod train`` on synthetic data improves the validation AP over the untrained model
(slow: about 2 minutes of two CPU cores)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from cod_core.cli.main import build_cli
from cod_core.engine import build_model, load_run_config
from cod_core.engine.batchnorm import recalibrate_batchnorm
from cod_core.engine.data import FrameOrder, batches, build_dataset, frame_loader
from cod_core.engine.distributed import DistContext
from cod_core.engine.evaluation import evaluate_model
from cod_core.engine.trainer import seed_everything

FRAMES = 40  # 32 train, 8 val
STEPS = 160


@pytest.mark.slow
def test_short_training_improves_validation_ap(tmp_path):
    root, out = tmp_path / "synthetic", tmp_path / "run"
    sets = ["--set", f"data.options.frames={FRAMES}", "--set", "eval.every_epochs=0"]
    result = CliRunner().invoke(build_cli(), [
        "train", "--lidar-only", "--detector", "pointpillars", "--data-root", str(root),
        "--max-steps", str(STEPS), "--workers", "1", "--out", str(out), "--no-progress", *sets,
    ])  # fmt: skip
    assert result.exit_code == 0, result.output
    config = load_run_config(out / "config.toml")
    seed_everything(int(config["seed"]))
    untrained = build_model(config)  # the trained run's starting weights
    train_frames = build_dataset(config, "train", train=False)
    loader = frame_loader(train_frames, batch_size=2, input_size=None,
                          order=FrameOrder(16, shuffle=False, seed=0), num_workers=0)  # fmt: skip
    recalibrate_batchnorm(untrained, batches(loader))  # evaluated as the trained one is
    before = evaluate_model(untrained, build_dataset(config, "val", train=False), kind="lidar",
                            class_names=("Car",), context=DistContext(), batch_size=2,
                            num_workers=0)  # fmt: skip
    import json

    evals = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()
             if '"type": "eval"' in line]  # fmt: skip
    after = evals[-1]["metrics"]
    assert after["map/bev/moderate"] > before["map/bev/moderate"] + 2.0, (before, after)
    assert after["map/bbox/moderate"] > before["map/bbox/moderate"] + 2.0, (before, after)
    assert after["cp/Car"] > before["cp/Car"], (before, after)
