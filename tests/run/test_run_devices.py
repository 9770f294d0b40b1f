"""``cod run --devices 2``: each training runs under torchrun in two processes (gloo on CPU,
the GPU path's multi-device code: rank 0 writes, the done file, prediction from its
checkpoint), and the run completes every stage (slow: torchrun start-up per training)."""

from __future__ import annotations

import json
import tomllib

import pytest


@pytest.mark.slow
def test_a_two_process_run_trains_every_model_under_torchrun(micro_run, tmp_path):
    out = tmp_path / "run"
    result = micro_run("--detector", "pointpillars", "--devices", "2", "--out", str(out))
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["plan"]["settings"]["devices"] == 2
    for training in ("cod", "image", "lidar"):
        folder = out / "train" / training
        config = tomllib.loads((folder / "run_config.toml").read_text())  # torchrun's config
        assert config["runtime"]["devices"] == 2
        log = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]
        steps = [r["step"] for r in log if r["type"] == "train"]
        assert steps and steps[-1] == config["optimization"]["max_steps"]
        assert (folder / "checkpoints" / "last.pt").is_file()
    predictions = [p for p in (out / "predict").iterdir() if p.is_dir() and p.name[0] != "."]
    assert len(predictions) == 13
    assert all((out / "eval" / f"{p.name}.json").is_file() for p in predictions)
