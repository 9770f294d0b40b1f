"""``cod train --init``: upstream weights (OpenPCDet, RT-DETR key layouts from the
``upstream_keys`` fixtures, random values) loaded before the first step, reported, and the
options they need saved in the run config so that the checkpoint rebuilds the same model."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner

from cod_core.cli.main import build_cli
from cod_core.engine import load_checkpoint, load_run_config


def _random_state(fixture_path) -> dict[str, torch.Tensor]:
    keys = json.loads(fixture_path.read_text())["keys"]
    gen = torch.Generator().manual_seed(0)
    return {
        k: torch.randint(1, 100, shape, generator=gen)
        if k.endswith("num_batches_tracked") or k == "global_step"
        else torch.randn(shape, generator=gen)
        for k, shape in keys.items()
    }


def _train(root, out, *args: str) -> tuple[int, str]:
    result = CliRunner().invoke(build_cli(), [
        "train", "--preset", "kitti", "--dataset", "synthetic", "--data-root", str(root),
        "--set", "data.options.frames=10", "--max-steps", "1", "--batch-size", "1",
        "--workers", "0", "--set", "optimization.lr=0.0", "--set", "optimization.ema=false",
        "--set", "eval.every_epochs=0", "--set", "eval.precise_bn_frames=0",
        "--set", "data.augment=false", "--set", "model.class_names=['Car']",
        "--out", str(out), "--no-progress", *args,
    ])  # fmt: skip
    return result.exit_code, result.output


def test_lidar_init_loads_openpcdet_weights(shared_dir, synthetic_root, tmp_path):
    upstream = _random_state(shared_dir / "fixtures/upstream_keys/openpcdet_pointpillar_kitti.json")
    path = tmp_path / "pointpillar_7728.pth"
    torch.save({"model_state": upstream, "epoch": 80}, path)
    code, output = _train(synthetic_root, tmp_path / "run", "--lidar-only", "--init",
                          f"lidar={path}")  # fmt: skip
    assert code == 0, output
    model, config = load_checkpoint(tmp_path / "run/checkpoints/last.pt", use_ema=False)
    assert config["model"]["init"] == [f"lidar={path}"]
    weights = model.state_dict()  # lr 0: the step left the loaded weights as they were
    torch.testing.assert_close(weights["vfe.layers.0.linear.weight"],
                               upstream["vfe.pfn_layers.0.linear.weight"], rtol=0, atol=0)  # fmt: skip
    torch.testing.assert_close(weights["backbone_2d.blocks.0.0.weight"],
                               upstream["backbone_2d.blocks.0.1.weight"], rtol=0, atol=0)  # fmt: skip
    assert not torch.equal(
        weights["head.conv_cls.weight"][:1], upstream["dense_head.conv_cls.weight"][:1]
    )
    log = [json.loads(line) for line in (tmp_path / "run/log.jsonl").read_text().splitlines()]
    (init,) = [r for r in log if r["type"] == "init"]
    assert "Class head re-initialized" in init["summary"]  # 3 KITTI classes -> Car only


def test_image_init_saves_the_upstream_compatible_mode(shared_dir, synthetic_root, tmp_path):
    upstream = _random_state(shared_dir / "fixtures/upstream_keys/rtdetr_r18vd_coco.json")
    path = tmp_path / "rtdetr_r18vd_dec3_6x_coco_from_paddle.pth"
    torch.save({"ema": {"module": upstream}}, path)
    code, output = _train(synthetic_root, tmp_path / "run", "--image-only", "--init",
                          f"image={path}")  # fmt: skip
    assert code == 0, output
    saved = load_run_config(tmp_path / "run/config.toml")
    assert saved["model"]["overrides"]["encoder"]["pos_embed_row_first"] is True  # RT-DETR's own
    model, _ = load_checkpoint(tmp_path / "run/checkpoints/last.pt", use_ema=False)
    rtdetr = next(m for m in model.modules() if type(m).__name__ == "RTDETR")
    assert rtdetr.encoder.pos_embed_row_first
    assert rtdetr.decoder.query_selection.topk_invalid_anchors


def test_bad_init_specs_are_one_line(synthetic_root, tmp_path):
    for args, message in (
        (["--lidar-only", "--init", "image=x.pth"], "has no image branch"),
        (["--lidar-only", "--init", "radar=x.pth"], "unknown role 'radar'"),
        (["--lidar-only", "--init", f"lidar={tmp_path / 'missing.pth'}"], "missing.pth"),
    ):
        code, output = _train(synthetic_root, tmp_path / "bad", *args)
        assert code == 1 and message in output, output
        assert len(output.strip().splitlines()) == 1
    pytest.importorskip("cod_core.weights")
