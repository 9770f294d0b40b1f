"""Every registered detector (built-ins and installed plugins) builds into a
ConsistencyDetector that trains and predicts on toy frames."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from cod_core.fusion import build_consistency_detector, build_image_detector
from cod_core.plugins import list_detectors
from cod_core.structures import ConsistentDetections, collate
from cod_core.testing import toy_frames

CLASSES = ("Car", "Pedestrian", "Cyclist")
DETECTORS = [spec.name for spec in list_detectors()]


def test_the_example_plugin_is_among_the_detectors() -> None:
    assert {"pointpillars", "centerpoint"} <= set(DETECTORS)
    if "bev-cluster" not in DETECTORS:
        pytest.skip("the example plugin (cod-plugin-example) is not installed")


@pytest.mark.parametrize("name", DETECTORS)
def test_consistency_detector_conformance(name: str) -> None:
    torch.manual_seed(0)
    model = build_consistency_detector(detector=name, preset="tiny", class_names=CLASSES)
    assert model.name == f"cod:{name}" and model.class_names == CLASSES
    frames = toy_frames(2, seed=11, with_images=True, class_names=CLASSES)
    batch = collate(frames, model.input_size)

    model.train()
    out = model(batch)
    assert all(torch.isfinite(v).all() and v.ndim == 0 for v in out.losses.values())
    image_keys = [k for k in out.losses if k.startswith("image/")]
    lidar_keys = [k for k in out.losses if k.startswith("lidar/")]
    assert image_keys
    learned = any(p.requires_grad for p in model.detector3d.parameters())
    assert bool(lidar_keys) == learned, (name, lidar_keys)
    sum(out.losses.values()).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.image_head.parameters())
    if learned:
        assert any(
            p.grad is not None and p.grad.abs().sum() > 0 for p in model.detector3d.parameters()
        )

    model.eval()
    with torch.no_grad():
        result = model(batch)
    assert len(result.detections) == len(frames)
    for det, frame in zip(result.detections, frames):
        assert isinstance(det, ConsistentDetections)
        height, width = frame.image.shape[:2]
        assert torch.isfinite(det.boxes2d).all() and torch.isfinite(det.scores).all()
        assert (det.boxes2d >= 0).all() and (det.boxes2d[:, [0, 2]] <= width - 1).all()
        assert (det.boxes2d[:, [1, 3]] <= height - 1).all()
        assert ((det.scores >= 0) & (det.scores <= 1)).all()
        assert set(det.labels.tolist()) <= set(range(len(CLASSES)))


def test_image_detector_on_a_batch() -> None:
    torch.manual_seed(0)
    model = build_image_detector(preset="tiny", class_names=CLASSES)
    assert model.name == "rtdetr" and model.input_size == (128, 384)
    batch = collate(toy_frames(2, seed=12, with_images=True), model.input_size)
    model.train()
    out = model(batch)
    assert out.losses and all(torch.isfinite(v) for v in out.losses.values())
    sum(out.losses.values()).backward()
    model.eval()
    with torch.no_grad():
        out = model(batch)
    assert out.losses == {} and len(out.detections) == 2
    assert (out.detections[0].boxes[:, 2] <= 1241).all()


def _full_and_lean(model: torch.nn.Module) -> tuple:
    """``model`` (in training mode) on two toy frames read in full and with
    ``needs_detections=False``, each forward from the same seed; asserts equal losses."""
    frames = toy_frames(2, seed=11, with_images=True, class_names=CLASSES)
    batch = collate(frames, model.input_size)
    torch.manual_seed(0)
    full = model(batch)
    torch.manual_seed(0)
    lean = model(dataclasses.replace(batch, needs_detections=False))
    assert full.losses.keys() == lean.losses.keys() and full.losses
    assert all(torch.equal(full.losses[k], lean.losses[k]) for k in full.losses)
    assert len(lean.detections) == len(frames)
    return full, lean


@pytest.mark.parametrize("name", DETECTORS)
def test_a_step_that_reads_only_losses_keeps_the_lidar_queries(name: str) -> None:
    """With ``needs_detections=False`` (a training step) the fusion skips its own final
    detections but still decodes the 3D detections it builds queries from: same losses."""
    model = build_consistency_detector(detector=name, preset="tiny", class_names=CLASSES).train()
    full, lean = _full_and_lean(model)
    for x, y in zip(full.detections3d, lean.detections3d, strict=True):
        assert torch.equal(x.boxes, y.boxes) and torch.equal(x.scores, y.scores)


def test_the_image_detector_trains_the_same_without_decoding() -> None:
    model = build_image_detector(preset="tiny", class_names=CLASSES).train()
    _, lean = _full_and_lean(model)
    assert all(len(d) == 0 for d in lean.detections)
