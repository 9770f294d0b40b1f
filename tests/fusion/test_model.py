"""ConsistencyDetector behaviour: ids by construction, permutation equivariance, targets never
read at inference, the joint loss and its gradients, and the fallbacks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cod_core.fusion import FusionConfig, build_consistency_detector
from cod_core.rtdetr.box_ops import box_cxcywh_to_xyxy
from cod_core.structures import Annotations, Detections3D, Frame, collate
from cod_core.testing import toy_frames

from .conftest import CLASSES, INPUT_SIZE, fixed_cod, gt_detections


def _eval(model, batch):
    model.eval()
    with torch.no_grad():
        return model(batch)


@pytest.mark.parametrize("policy", ["separate", "joint", "extra_sees_topk"])
def test_permuting_the_3d_detections_permutes_the_2d_outputs(toy_batch, policy) -> None:
    model, detector = fixed_cod(attention=policy)
    dets = gt_detections(toy_batch)
    dets = [dataclasses.replace(d, scores=torch.full_like(d.scores, 0.8)) for d in dets]  # ties
    detector.detections = dets
    base = _eval(model, toy_batch).detections
    perms = [torch.randperm(len(d), generator=torch.Generator().manual_seed(3)) for d in dets]
    detector.detections = [
        Detections3D(boxes=d.boxes[p], scores=d.scores[p], labels=d.labels[p])
        for d, p in zip(dets, perms)
    ]
    permuted = _eval(model, toy_batch).detections
    for a, b, p in zip(base, permuted, perms):
        assert len(a) == len(b) == len(p)
        torch.testing.assert_close(b.boxes3d, a.boxes3d[p])
        torch.testing.assert_close(b.boxes2d, a.boxes2d[p], atol=1e-3, rtol=0)
        torch.testing.assert_close(b.scores, a.scores[p], atol=1e-5, rtol=0)


def test_each_output_row_is_one_query_3d_box_and_its_decoded_2d_box(toy_batch) -> None:
    model, detector = fixed_cod()
    detector.detections = gt_detections(toy_batch)
    out = _eval(model, toy_batch)
    boxes = out.image.extra.boxes[-1]  # (B, Q, 4) normalized cxcywh, last decoder layer
    h, w = INPUT_SIZE
    for b, det in enumerate(out.detections):
        assert len(det) > 0
        ids = det.ids
        torch.testing.assert_close(det.boxes3d, out.queries.boxes3d[b, ids])
        source = out.queries.source[b, ids]
        torch.testing.assert_close(det.boxes3d, detector.detections[b].boxes[source])
        pixels = box_cxcywh_to_xyxy(boxes[b, ids]) * torch.tensor([w, h, w, h])
        original = toy_batch.boxes_to_original_pixels(pixels, b)
        height, width = (int(v) for v in toy_batch.original_sizes[b])
        original = torch.minimum(
            original.clamp(min=0), torch.tensor([width - 1, height - 1] * 2).float()
        )
        torch.testing.assert_close(det.boxes2d, original)
        assert torch.unique(ids).numel() == len(ids)


def test_inference_never_reads_targets(toy_batch) -> None:
    model = build_consistency_detector(detector="pointpillars", class_names=CLASSES)
    with_targets = _eval(model, toy_batch)
    blind = _eval(model, dataclasses.replace(toy_batch, targets=None))
    for a, b in zip(with_targets.detections, blind.detections):
        for name in ("boxes3d", "boxes2d", "scores", "labels", "ids"):
            torch.testing.assert_close(getattr(a, name), getattr(b, name))
        torch.testing.assert_close(a.image_only.boxes, b.image_only.boxes)


def test_joint_loss_reaches_both_branches_and_alpha_scales_the_image_term(toy_batch) -> None:
    model = build_consistency_detector(detector="pointpillars", class_names=CLASSES).train()
    torch.manual_seed(1)
    losses = model(toy_batch).losses
    lidar = {k: v for k, v in losses.items() if k.startswith("lidar/")}
    image = {k: v for k, v in losses.items() if k.startswith("image/")}
    assert lidar and image and len(lidar) + len(image) == len(losses)
    assert "image/loss_bbox_extra_0" in image
    sum(losses.values()).backward()

    def grad_norm(module: torch.nn.Module) -> float:
        return sum(float(p.grad.abs().sum()) for p in module.parameters() if p.grad is not None)

    assert grad_norm(model.detector3d) > 0
    assert grad_norm(model.image_head) > 0
    assert grad_norm(model.query_content.class_embed) > 0

    model.fusion = dataclasses.replace(model.fusion, alpha=2.5)
    torch.manual_seed(1)
    scaled = model(toy_batch).losses
    for key, value in losses.items():
        factor = 2.5 if key.startswith("image/") else 1.0
        torch.testing.assert_close(
            scaled[key].detach(), factor * value.detach(), rtol=1e-4, atol=1e-6
        )


def _finite(losses: dict) -> bool:
    return all(torch.isfinite(v).all() for v in losses.values())


def test_fallback_zero_detections(toy_batch) -> None:
    model, _detector = fixed_cod()
    model.train()
    out = model(toy_batch)  # no detections: every sample falls back to jittered ground truth
    assert _finite(out.losses) and out.losses["image/loss_bbox_extra_0"] > 0
    assert out.queries.valid.sum() == sum(len(t.labels) for t in toy_batch.targets)
    sum(out.losses.values()).backward()
    evaluated = _eval(model, toy_batch)
    assert all(len(d) == 0 for d in evaluated.detections)


def test_fallback_zero_ground_truth() -> None:
    frames = toy_frames(2, seed=6, with_images=True)
    frames = [dataclasses.replace(f, annotations=Annotations.empty(CLASSES)) for f in frames]
    batch = collate(frames, INPUT_SIZE)
    for negatives in (False, True):
        model = build_consistency_detector(
            detector="pointpillars", class_names=CLASSES, negatives=negatives
        ).train()
        out = model(batch)
        assert _finite(out.losses)
        assert float(out.losses["image/loss_bbox_extra_0"].detach()) == 0.0
        sum(out.losses.values()).backward()


def test_fallback_frame_without_points() -> None:
    frames = toy_frames(2, seed=7, with_images=True)
    frames[1] = dataclasses.replace(frames[1], points=np.zeros((0, 4), np.float32))
    batch = collate(frames, INPUT_SIZE)
    model = build_consistency_detector(detector="pointpillars", class_names=CLASSES).train()
    out = model(batch)
    assert _finite(out.losses)
    sum(out.losses.values()).backward()
    assert len(_eval(model, batch).detections) == 2


def test_fallback_lidar_only_frames_without_calibration() -> None:
    frames = toy_frames(2, seed=8)  # no images
    frames = [
        Frame(
            frame_id=f.frame_id, points=f.points, image=None, calib=None, annotations=f.annotations
        )
        for f in frames
    ]
    batch = collate(frames, INPUT_SIZE)
    assert batch.images is None and batch.calib_used == [None, None]
    model = build_consistency_detector(detector="pointpillars", class_names=CLASSES).train()
    out = model(batch)
    assert out.losses and all(k.startswith("lidar/") for k in out.losses) and _finite(out.losses)
    sum(out.losses.values()).backward()
    out = _eval(model, batch)
    assert [len(d) for d in out.detections] == [0, 0] and len(out.detections3d) == 2


def test_fallback_sample_whose_calibration_is_missing(toy_batch) -> None:
    model, detector = fixed_cod()
    detector.detections = gt_detections(toy_batch)
    batch = dataclasses.replace(toy_batch, calib_used=[toy_batch.calib_used[0], None])
    out = _eval(model, batch)
    assert len(out.detections[0]) > 0 and len(out.detections[1]) == 0
    model.train()
    losses = model(batch).losses
    assert _finite(losses)


def test_fallback_all_queries_outside_the_image(toy_batch) -> None:
    model, detector = fixed_cod()
    behind = torch.tensor(
        [[-12.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0], [-20.0, 3.0, -1.0, 4.0, 1.6, 1.5, 1.0]]
    )
    detector.detections = [
        Detections3D(
            boxes=behind, scores=torch.tensor([0.9, 0.8]), labels=torch.zeros(2, dtype=torch.int64)
        )
    ] * 2
    out = _eval(model, toy_batch)
    assert not out.queries.valid.any()
    assert all(len(d) == 0 for d in out.detections)
    assert torch.isfinite(out.image.extra.boxes).all()
    model.train()
    out = model(toy_batch)  # no usable detection: falls back to the ground truth
    assert _finite(out.losses) and (out.queries.source[out.queries.valid] == -1).all()


def test_options_are_checked_and_the_config_is_json() -> None:
    import json

    from cod_core.fusion import FusionConfigError, consistency_detector_from_config

    with pytest.raises(FusionConfigError, match="unknown COD override"):
        build_consistency_detector(detector="pointpillars", class_names=CLASSES, nope=1)
    with pytest.raises(FusionConfigError, match="reference_box"):
        FusionConfig(reference_box="centre")
    with pytest.raises(FusionConfigError, match="unknown COD preset"):
        build_consistency_detector(detector="pointpillars", preset="huge", class_names=CLASSES)
    model = build_consistency_detector(
        detector="centerpoint",
        class_names=CLASSES,
        fusion={"negatives": True},
        attention="separate",
    )
    text = json.dumps(model.config)
    assert model.name == "cod:centerpoint" and model.input_size == (128, 384)
    rebuilt = consistency_detector_from_config(json.loads(text))
    assert rebuilt.fusion == model.fusion and rebuilt.fusion.negatives
    assert sum(p.numel() for p in rebuilt.parameters()) == sum(
        p.numel() for p in model.parameters()
    )


def test_presets_are_data_and_kitti_combines_the_published_plans() -> None:
    from cod_core.fusion import list_presets

    assert list_presets() == ["kitti", "tiny"]
    model = build_consistency_detector(detector="pointpillars", preset="kitti", class_names=CLASSES)
    assert model.input_size == (192, 640) and model.config["detector_preset"] == "kitti"
    assert model.config["rtdetr_config"]["backbone"]["depth"] == 18
    assert model.image_head.hidden_dim == 256 and model.fusion.max_lidar_queries == 100
