"""COD under autocast (mixed-precision training on CUDA; CPU autocast stands in here): the
LiDAR queries' geometry, the decoder's boxes, the losses and the detections stay float32
(:mod:`cod_core.mixed_precision`). The 3D detectors' part is in the detectors' conformance
test, run over every registered detector."""

from __future__ import annotations

import pytest
import torch

from cod_core.fusion import build_consistency_detector, build_image_detector
from cod_core.fusion.content import sample_memory
from cod_core.structures import collate
from cod_core.testing import toy_frames

from .conftest import CLASSES, fixed_cod, gt_detections

DTYPES = [
    pytest.param(torch.bfloat16, id="bf16"),  # what the engine picks on a GPU that has it
    pytest.param(torch.float16, id="fp16", marks=pytest.mark.slow),
]


def _check_float32_losses_and_gradients(model: torch.nn.Module, losses: dict) -> None:
    assert losses
    for key, loss in losses.items():
        assert loss.dtype == torch.float32 and loss.dim() == 0 and torch.isfinite(loss), key
    sum(losses.values()).backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("dtype", DTYPES)
def test_cod_trains_and_predicts_in_float32_under_autocast(dtype) -> None:
    torch.manual_seed(0)
    model = build_consistency_detector(detector="pointpillars", preset="tiny", class_names=CLASSES)
    batch = collate(toy_frames(2, seed=11, with_images=True, class_names=CLASSES), model.input_size)
    model.train()
    with torch.autocast("cpu", dtype=dtype):
        out = model(batch)
    assert out.queries.reference.dtype == out.queries.boxes3d.dtype == torch.float32
    for group in (out.image.decoder, out.image.encoder, out.image.denoising, out.image.extra):
        assert group.logits.dtype == group.boxes.dtype == torch.float32
    _check_float32_losses_and_gradients(model, out.losses)
    model.eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=dtype):
        result = model(batch)
    assert len(result.detections) == 2
    for det in result.detections:
        assert det.boxes3d.dtype == det.boxes2d.dtype == det.scores.dtype == torch.float32
        assert torch.isfinite(det.boxes2d).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_lidar_query_boxes_are_not_rounded_under_autocast(toy_batch, dtype) -> None:
    """The same 3D detections give the same query boxes with and without autocast, and (the
    box heads start at zero, so every layer returns its reference) the same decoder boxes:
    bfloat16 would round a normalized coordinate near 1 to steps of 1/256."""
    model, detector = fixed_cod()
    detector.detections = gt_detections(toy_batch)
    model.eval()
    with torch.no_grad():
        plain = model(toy_batch)
        with torch.autocast("cpu", dtype=dtype):
            mixed = model(toy_batch)
    assert plain.queries.valid.any()
    assert torch.equal(mixed.queries.reference, plain.queries.reference)
    assert torch.equal(mixed.image.extra.boxes, plain.image.extra.boxes)
    valid = plain.queries.valid
    last = plain.image.extra.boxes[-1][valid]
    assert torch.allclose(last, plain.queries.reference[valid], atol=1e-6)  # zero-init heads
    for a, b in zip(mixed.detections, plain.detections, strict=True):
        assert torch.equal(a.boxes3d, b.boxes3d) and torch.equal(a.ids, b.ids)
        assert a.boxes2d.dtype == torch.float32
        assert torch.allclose(a.boxes2d, b.boxes2d, atol=1e-3)


@pytest.mark.parametrize("dtype", DTYPES)
def test_the_matching_baselines_rtdetr_under_autocast(dtype) -> None:
    torch.manual_seed(0)
    model = build_image_detector(preset="tiny", class_names=CLASSES).train()
    batch = collate(toy_frames(2, seed=12, with_images=True), model.input_size)
    with torch.autocast("cpu", dtype=dtype):
        out = model(batch)
    _check_float32_losses_and_gradients(model, out.losses)
    model.eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=dtype):
        out = model(batch)
    assert all(d.boxes.dtype == d.scores.dtype == torch.float32 for d in out.detections)


def test_image_memory_is_sampled_at_the_unrounded_reference_boxes() -> None:
    """The query content's memory samples at the reference boxes; under autocast (bfloat16
    feature maps) the sampling still uses the float32 boxes, so it equals a float32 sampling
    of the same (rounded) maps."""
    torch.manual_seed(0)
    feats = [
        torch.randn(1, 8, 12, 40).to(torch.bfloat16),
        torch.randn(1, 8, 6, 20).to(torch.bfloat16),
    ]
    reference = torch.tensor([[[0.7431, 0.5127, 0.0613, 0.1419], [0.9052, 0.3333, 0.02, 0.05]]])
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed = sample_memory(feats, reference, 3)
    plain = sample_memory([f.float() for f in feats], reference, 3)
    assert mixed.dtype == torch.float32 and torch.equal(mixed, plain)
