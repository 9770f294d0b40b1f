"""Forward + backward of the tiny preset with the criterion; inference path; input errors."""

from __future__ import annotations

import pytest
import torch

from cod_core.rtdetr import (
    RTDETRInputError,
    RTDETROutput,
    TargetError,
    build_criterion,
    build_postprocessor,
    build_rtdetr,
)
from cod_core.rtdetr.outputs import QueryGroupOutput


def _targets():
    return [
        {
            "boxes": torch.tensor([[0.3, 0.4, 0.2, 0.3], [0.7, 0.6, 0.1, 0.2]]),
            "labels": torch.tensor([0, 1]),
        },
        {"boxes": torch.tensor([[0.5, 0.5, 0.4, 0.4]]), "labels": torch.tensor([1])},
    ]


def test_forward_backward_tiny():
    torch.manual_seed(0)
    model = build_rtdetr("tiny", num_classes=2).train()
    criterion = build_criterion("tiny", num_classes=2)
    images = torch.rand(2, 3, 128, 384)
    out = model(images, _targets())
    assert out.logits.shape == (2, 100, 2) and out.boxes.shape == (2, 100, 4)
    assert out.decoder.logits.shape == (3, 2, 100, 2)
    assert out.encoder.boxes.shape == (1, 2, 100, 4)
    assert (
        out.denoising is not None and out.denoising.boxes.shape[2] == out.denoising_meta.num_queries
    )
    losses = criterion(out, _targets())
    # 3 decoder layers + encoder + 3 denoising layers, each vfl/bbox/giou
    assert len(losses) == 7 * 3
    total = sum(losses.values())
    assert torch.isfinite(total)
    total.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert model.backbone.stem[0].conv.weight.grad.abs().sum() > 0


def test_one_sgd_step_lowers_the_loss_on_the_same_batch():
    torch.manual_seed(0)
    model = build_rtdetr("tiny", num_classes=2, num_denoising=0).train()
    criterion = build_criterion("tiny", num_classes=2)
    images = torch.rand(2, 3, 64, 128)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    before = None
    for _ in range(5):
        loss = sum(criterion(model(images, _targets()), _targets()).values())
        before = loss.item() if before is None else before
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after = sum(criterion(model(images, _targets()), _targets()).values()).item()
    assert after < before


def test_eval_and_postprocess_to_input_pixels():
    torch.manual_seed(0)
    model = build_rtdetr("tiny", num_classes=2).eval()
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 128))
    assert out.denoising is None and out.extra is None and out.image_size == (64, 128)
    dets = build_postprocessor("tiny")(out)
    assert len(dets) == 1 and dets[0].boxes.shape == (100, 4)
    assert torch.all(dets[0].scores[:-1] >= dets[0].scores[1:])


def test_postprocessor_hand_case():
    logits = torch.full((1, 3, 2), -10.0)
    logits[0, 1, 0] = 3.0  # best: query 1, class 0
    logits[0, 2, 1] = 1.0  # second: query 2, class 1
    boxes = torch.tensor([[[0.5, 0.5, 0.2, 0.2], [0.25, 0.5, 0.5, 1.0], [0.75, 0.25, 0.1, 0.1]]])
    group = QueryGroupOutput(logits=logits[None], boxes=boxes[None])
    out = RTDETROutput(
        logits=logits,
        boxes=boxes,
        decoder=group,
        encoder=group,
        denoising=None,
        denoising_meta=None,
        extra=None,
        extra_features=None,
        image_size=(100, 200),
    )
    dets = build_postprocessor("tiny", num_top_queries=2)(out)[0]
    assert dets.query_index.tolist() == [1, 2] and dets.labels.tolist() == [0, 1]
    assert torch.allclose(
        dets.boxes, torch.tensor([[0.0, 0.0, 100.0, 100.0], [140.0, 20.0, 160.0, 30.0]])
    )
    assert torch.allclose(dets.scores, torch.sigmoid(torch.tensor([3.0, 1.0])))


def test_bad_inputs_are_clear_errors():
    model = build_rtdetr("tiny", num_classes=2)
    with pytest.raises(RTDETRInputError, match="divisible by 32"):
        model(torch.rand(1, 3, 100, 128))
    with pytest.raises(RTDETRInputError, match=r"\(B, 3, H, W\)"):
        model(torch.rand(3, 64, 64))
    with pytest.raises(RTDETRInputError, match="float"):
        model(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    images = torch.rand(1, 3, 64, 64)
    with pytest.raises(TargetError, match="labels must be in"):
        model(
            images, [{"boxes": torch.tensor([[0.5, 0.5, 0.1, 0.1]]), "labels": torch.tensor([2])}]
        )
    with pytest.raises(TargetError, match="normalized"):
        model(
            images,
            [{"boxes": torch.tensor([[50.0, 50.0, 10.0, 10.0]]), "labels": torch.tensor([0])}],
        )
    with pytest.raises(TargetError, match="1 targets for a batch of 2"):
        model(torch.rand(2, 3, 64, 64), [{"boxes": torch.zeros(0, 4), "labels": torch.zeros(0)}])
