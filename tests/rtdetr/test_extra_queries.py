"""The COD hook: extra query groups come back in the caller's order, the "separate" policy
leaves the top-k queries untouched, padding hides queries, the criterion takes a given
assignment."""

from __future__ import annotations

import pytest
import torch

from cod_core.rtdetr import (
    ExtraQueries,
    ExtraQueryError,
    build_criterion,
    build_postprocessor,
    build_rtdetr,
)

H, W = 64, 128


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_rtdetr("tiny", num_classes=3, num_queries=30).eval()


def _extra(g, b=2, q=5, d=64, policy="separate"):
    centres = torch.rand(b, q, 2, generator=g) * 0.6 + 0.2
    sizes = torch.rand(b, q, 2, generator=g) * 0.2 + 0.05
    return ExtraQueries(
        boxes=torch.cat([centres, sizes], -1),
        content=torch.randn(b, q, d, generator=g),
        policy=policy,
    )


def test_separate_policy_leaves_topk_outputs_unchanged(model):
    g = torch.Generator().manual_seed(0)
    images = torch.rand(2, 3, H, W, generator=g)
    with torch.no_grad():
        plain = model(images)
        for policy in ("separate", "extra_sees_topk"):
            with_extra = model(images, extra=_extra(g, policy=policy))
            assert torch.allclose(plain.decoder.logits, with_extra.decoder.logits, atol=1e-5)
            assert torch.allclose(plain.decoder.boxes, with_extra.decoder.boxes, atol=1e-5)
            assert with_extra.extra.logits.shape == (3, 2, 5, 3)
            assert with_extra.extra_features.shape == (2, 5, 64)
        joint = model(images, extra=_extra(g, policy="joint"))
    # the joint policy really couples the groups (so the check above is not vacuous)
    assert not torch.allclose(plain.decoder.logits, joint.decoder.logits, atol=1e-4)


def test_separate_policy_in_training_with_denoising():
    torch.manual_seed(0)
    net = build_rtdetr("tiny", num_classes=3, num_queries=30).train()
    g = torch.Generator().manual_seed(5)
    images = torch.rand(2, 3, H, W, generator=g)
    targets = [
        {"boxes": torch.tensor([[0.3, 0.4, 0.2, 0.2]]), "labels": torch.tensor([1])},
        {
            "boxes": torch.tensor([[0.6, 0.5, 0.2, 0.3], [0.2, 0.2, 0.1, 0.1]]),
            "labels": torch.tensor([0, 2]),
        },
    ]
    torch.manual_seed(1)  # same denoising noise in both runs
    plain = net(images, targets)
    torch.manual_seed(1)
    with_extra = net(images, targets, extra=_extra(g))
    assert plain.denoising is not None
    assert torch.allclose(plain.decoder.boxes, with_extra.decoder.boxes, atol=1e-5)
    assert torch.allclose(plain.denoising.logits, with_extra.denoising.logits, atol=1e-4)


def test_outputs_follow_the_callers_order(model):
    g = torch.Generator().manual_seed(1)
    images = torch.rand(2, 3, H, W, generator=g)
    extra = _extra(g, q=6)
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    permuted = ExtraQueries(
        boxes=extra.boxes[:, perm], content=extra.content[:, perm], policy="separate"
    )
    with torch.no_grad():
        a = model(images, extra=extra)
        b = model(images, extra=permuted)
    assert torch.allclose(a.extra.boxes[:, :, perm], b.extra.boxes, atol=1e-5)
    assert torch.allclose(a.extra.logits[:, :, perm], b.extra.logits, atol=1e-4)
    # query i's first-layer box starts from the caller's box i (small refinement, same place)
    first = a.extra.boxes[0]
    assert (first[..., :2] - extra.boxes[..., :2]).abs().max() < 0.25


def test_padding_mask_hides_padded_queries(model):
    g = torch.Generator().manual_seed(2)
    images = torch.rand(2, 3, H, W, generator=g)
    extra = _extra(g, q=4)
    # image 1 has only its first two queries; its padded slots hold garbage
    valid = torch.tensor([[True, True, True, True], [True, True, False, False]])
    garbage = extra.content.clone()
    garbage[1, 2:] = 100.0
    padded = ExtraQueries(boxes=extra.boxes, content=garbage, valid=valid)
    with torch.no_grad():
        out = model(images, extra=padded)
        alone = model(
            images[1:], extra=ExtraQueries(boxes=extra.boxes[1:, :2], content=extra.content[1:, :2])
        )
    assert torch.allclose(out.extra.boxes[:, 1, :2], alone.extra.boxes[:, 0], atol=1e-5)
    assert torch.allclose(out.extra.logits[:, 1, :2], alone.extra.logits[:, 0], atol=1e-4)
    detections = build_postprocessor("tiny").extra(out)
    assert [d.boxes.shape[0] for d in detections] == [4, 2]
    assert detections[1].query_index.tolist() == [0, 1]


def test_criterion_with_given_assignment_and_with_matching(model):
    g = torch.Generator().manual_seed(3)
    model.train()
    try:
        images = torch.rand(2, 3, H, W, generator=g)
        extra = _extra(g, q=3)
        extra.content.requires_grad_(True)
        targets = [
            {
                "boxes": torch.tensor([[0.3, 0.4, 0.2, 0.2], [0.7, 0.5, 0.1, 0.3]]),
                "labels": torch.tensor([0, 2]),
            },
            {"boxes": torch.tensor([[0.5, 0.5, 0.3, 0.3]]), "labels": torch.tensor([1])},
        ]
        out = model(images, targets, extra=extra)
        criterion = build_criterion("tiny", num_classes=3)
        given = [
            (torch.tensor([2, 0]), torch.tensor([0, 1])),
            (torch.tensor([1]), torch.tensor([0])),
        ]
        losses = criterion(out, targets, extra_indices=given)
        extra_keys = [k for k in losses if "_extra_" in k]
        assert len(extra_keys) == 3 * 3  # 3 layers × (vfl, bbox, giou)
        sum(losses.values()).backward()
        assert extra.content.grad is not None and extra.content.grad.abs().sum() > 0
        matched = criterion(out, targets)
        assert len([k for k in matched if "_extra_" in k]) == 9
        skipped = criterion(out, targets, match_extra=False)
        assert not [k for k in skipped if "_extra_" in k]
        # the given assignment is what is used: L1 of layer 0 equals the hand computation
        boxes0 = out.extra.boxes[0].detach()
        hand = (boxes0[0, 2] - targets[0]["boxes"][0]).abs().sum() + (
            boxes0[0, 0] - targets[0]["boxes"][1]
        ).abs().sum()
        hand += (boxes0[1, 1] - targets[1]["boxes"][0]).abs().sum()
        assert losses["loss_bbox_extra_0"].item() == pytest.approx(5.0 * hand.item() / 3, rel=1e-5)
        with pytest.raises(ValueError, match="no extra queries"):
            criterion(model(images, targets), targets, extra_indices=given)
        with pytest.raises(ValueError, match="assigned twice"):
            criterion(
                out, targets, extra_indices=[(torch.tensor([0, 0]), torch.tensor([0, 1])), given[1]]
            )
    finally:
        model.eval()


def test_bad_extra_queries_are_clear_errors(model):
    images = torch.rand(1, 3, H, W)
    good = ExtraQueries(boxes=torch.full((1, 2, 4), 0.5), content=torch.zeros(1, 2, 64))
    with pytest.raises(ExtraQueryError, match="content"):
        model(images, extra=ExtraQueries(boxes=good.boxes, content=torch.zeros(1, 2, 32)))
    with pytest.raises(ExtraQueryError, match="policy"):
        model(images, extra=ExtraQueries(boxes=good.boxes, content=good.content, policy="mixed"))
    with pytest.raises(ExtraQueryError, match=r"\[0, 1\]"):
        model(images, extra=ExtraQueries(boxes=good.boxes * 3, content=good.content))
