"""The GPU path's models (``--preset kitti``: OpenPCDet's layer plans, RT-DETR-R18) run through
every stage of ``cod run`` on CPU, on the six real KITTI frames with a 4 / 2 split and a few steps
(slow: minutes on two cores; no CUDA here: mixed precision is tested on CPU autocast in
``tests/*/test_mixed_precision.py``, torchrun on CPU in ``test_run_devices.py``)."""

from __future__ import annotations

import json
import shutil
import tomllib

import pytest
import torch

from cod_core.engine.models import build_model


@pytest.mark.slow
def test_kitti_preset_runs_every_stage_on_real_frames(micro_run, kitti_samples, tmp_path):
    root = tmp_path / "kitti"
    shutil.copytree(kitti_samples, root)
    (root / "ImageSets").mkdir()
    (root / "ImageSets" / "train.txt").write_text("000000\n000001\n000002\n000003\n")
    (root / "ImageSets" / "val.txt").write_text("000004\n000005\n")
    out = tmp_path / "run"
    result = micro_run(
        "--preset", "kitti", "--detector", "pointpillars", "--data-root", str(root),
        "--out", str(out),
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["plan"]["settings"]["preset"] == "kitti"
    assert report["data"] == {
        "root": str(root), "dataset": "kitti", "source": "user data",
        "train_frames": 4, "val_frames": 2,
    }  # fmt: skip
    for training in ("cod", "image", "lidar"):
        config = tomllib.loads((out / "train" / training / "config.toml").read_text())
        assert config["model"]["preset"] == "kitti" and config["optimization"]["max_steps"] == 2
        # the trained weights are the kitti architecture's, not the tiny one's
        state = torch.load(
            out / "train" / training / "checkpoints" / "last.pt", map_location="cpu",
            weights_only=False,
        )["model"]  # fmt: skip
        shapes = {k: tuple(v.shape) for k, v in state.items()}
        kitti = build_model(config).state_dict()
        assert shapes == {k: tuple(v.shape) for k, v in kitti.items()}
        tiny = build_model({**config, "model": {**config["model"], "preset": "tiny"}}).state_dict()
        assert sum(v.numel() for v in tiny.values()) != sum(v.numel() for v in kitti.values())
    predictions = sorted(
        p.name for p in (out / "predict").iterdir() if p.is_dir() and p.name[0] != "."
    )
    assert len(predictions) == 13
    for name in predictions:
        assert sorted(f.name for f in (out / "predict" / name / "data").iterdir()) == [
            "000004.txt", "000005.txt",
        ]  # fmt: skip
        assert (out / "eval" / f"{name}.json").is_file()
    assert "NOT the benchmark" in (out / "report.md").read_text()
