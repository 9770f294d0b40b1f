"""PointPillars: the published parameter count, forward/backward, eval detections (overfit: test_overfit.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cod_core.structures import collate
from cod_core.testing import toy_frames
from cod_detectors.models.pointpillars import PointPillars, detector_spec


def count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def test_kitti_preset_has_the_published_parameter_count() -> None:
    model = detector_spec().create("kitti")
    assert count(model) == 4_834_888
    # the plan's shapes: 432 x 496 pillars, head at stride 2 with 6 anchors per location
    assert model.scatter.nx == 432 and model.scatter.ny == 496
    assert model.head.feature_map_size == (248, 216)
    assert model.head.num_anchors_per_location == 6
    assert model.max_voxels == {True: 16000, False: 40000}


def test_tiny_forward_backward_and_eval() -> None:
    torch.manual_seed(0)
    model = detector_spec().create("tiny")
    assert isinstance(model, PointPillars) and model.class_names == ("Car", "Pedestrian", "Cyclist")
    batch = collate(toy_frames(2, seed=3), None)
    out = model(batch)
    assert set(out.losses) == {"loss_cls", "loss_box", "loss_dir"}
    total = sum(out.losses.values())
    assert torch.isfinite(total) and total.item() > 0
    total.backward()
    assert model.head.conv_box.weight.grad.abs().sum() > 0
    assert model.vfe.layers[0].linear.weight.grad.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        first = model(batch).detections
        second = model(batch).detections
    assert len(first) == 2
    for a, b in zip(first, second):
        assert a.boxes.shape[1] == 7 and not a.boxes.requires_grad
        assert torch.equal(a.boxes, b.boxes) and torch.equal(a.scores, b.scores)


def test_empty_cloud_and_single_class() -> None:
    model = detector_spec().create("tiny", class_names=("Car",))
    assert model.head.num_anchors_per_location == 2
    frames = toy_frames(1, class_names=("Car",))
    frames[0].points = np.zeros((0, 4), np.float32)
    out = model(collate(frames, None))
    assert torch.isfinite(sum(out.losses.values()))
    assert len(out.detections) == 1


def test_unknown_class_and_bad_grid_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="no anchors for classes"):
        detector_spec().create("tiny", class_names=("Tram",))
    with pytest.raises(ValueError, match="one z layer"):
        detector_spec().create("tiny", voxel_size=[0.32, 0.32, 0.5])
