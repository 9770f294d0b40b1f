"""SECOND: the published layer plan's parameter count, forward/backward, eval (overfit: test_overfit.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cod_core.structures import collate
from cod_core.testing import toy_frames
from cod_detectors.models.second import SECOND, detector_spec


def count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def plan_parameter_count() -> int:
    """OpenPCDet second.yaml counted layer by layer (convs without bias + BN γ/β; 1×1 heads)."""

    def conv(cin: int, cout: int, k: int) -> int:
        return cin * cout * k + 2 * cout  # weight + BatchNorm

    backbone_3d = (
        conv(4, 16, 27)  # conv_input, submanifold
        + conv(16, 16, 27)  # stage 1
        + conv(16, 32, 27)
        + 2 * conv(32, 32, 27)  # stage 2
        + conv(32, 64, 27)
        + 2 * conv(64, 64, 27)  # stage 3
        + conv(64, 64, 27)
        + 2 * conv(64, 64, 27)  # stage 4
        + conv(64, 128, 3)  # conv_out (3, 1, 1)
    )
    bev = (
        conv(256, 128, 9)
        + 5 * conv(128, 128, 9)
        + conv(128, 256, 9)
        + 5 * conv(256, 256, 9)
        + conv(128, 256, 1)
        + conv(256, 256, 4)  # deconvs, strides 1 and 2
    )
    anchors, classes, bins, channels = 6, 3, 2, 512
    head = sum(channels * k + k for k in (anchors * classes, anchors * 7, anchors * bins))
    return backbone_3d + bev + head


def test_kitti_preset_parameter_count() -> None:
    model = detector_spec().create("kitti")
    assert count(model) == plan_parameter_count()
    assert abs(count(model) - 5.33e6) / 5.33e6 < 0.01
    assert model.backbone_3d.sparse_shape == [41, 1600, 1408]
    assert model.backbone_3d.output_depth() == 2  # 128 channels x 2 = 256 BEV features
    assert model.head.feature_map_size == (200, 176)


def test_tiny_forward_backward_and_eval() -> None:
    torch.manual_seed(0)
    model = detector_spec().create("tiny")
    assert isinstance(model, SECOND)
    batch = collate(toy_frames(2, seed=4), None)
    out = model(batch)
    assert set(out.losses) == {"loss_cls", "loss_box", "loss_dir"}
    total = sum(out.losses.values())
    assert torch.isfinite(total)
    total.backward()
    assert model.backbone_3d.conv_input[0].weight.grad.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        a, b = model(batch).detections, model(batch).detections
    assert len(a) == 2
    for x, y in zip(a, b):
        assert torch.equal(x.boxes, y.boxes) and torch.equal(x.labels, y.labels)


def test_empty_cloud() -> None:
    model = detector_spec().create("tiny", class_names=("Car",))
    frames = toy_frames(2, class_names=("Car",))
    frames[1].points = np.zeros((0, 4), np.float32)
    out = model(collate(frames, None))
    assert torch.isfinite(sum(out.losses.values()))
    model.eval()
    with torch.no_grad():
        assert len(model(collate(frames[1:], None)).detections) == 1


def test_bad_height_plan_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="num_bev_features"):
        detector_spec().create("tiny", num_bev_features=128)
