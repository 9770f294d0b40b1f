"""Box conversions, IoU and GIoU against hand-computed cases."""

from __future__ import annotations

import pytest
import torch

from cod_core.rtdetr.box_ops import (
    box_cxcywh_to_xyxy,
    box_xyxy_to_cxcywh,
    elementwise_box_iou,
    elementwise_generalized_box_iou,
    generalized_box_iou,
    inverse_sigmoid,
    pairwise_box_iou,
)


def test_format_round_trip_and_hand_case():
    xyxy = torch.tensor([[1.0, 2.0, 5.0, 4.0]])
    assert torch.equal(box_xyxy_to_cxcywh(xyxy), torch.tensor([[3.0, 3.0, 4.0, 2.0]]))
    boxes = torch.rand(20, 4)
    assert torch.allclose(box_xyxy_to_cxcywh(box_cxcywh_to_xyxy(boxes)), boxes, atol=1e-6)


def test_iou_and_giou_hand_cases():
    a = torch.tensor([[0.0, 0.0, 2.0, 2.0]])
    b = torch.tensor(
        [
            [1.0, 1.0, 3.0, 3.0],  # overlap 1, union 7, hull 9
            [0.0, 0.0, 2.0, 2.0],  # identical
            [3.0, 0.0, 4.0, 1.0],  # disjoint: union 5, hull 4×2 = 8
            [0.5, 0.5, 1.5, 1.5],  # contained: 1 / 4
        ]
    )
    iou, union = pairwise_box_iou(a, b)
    assert torch.allclose(iou[0], torch.tensor([1 / 7, 1.0, 0.0, 0.25]))
    assert torch.allclose(union[0], torch.tensor([7.0, 4.0, 5.0, 4.0]))
    giou = generalized_box_iou(a, b)[0]
    expected = torch.tensor([1 / 7 - (9 - 7) / 9, 1.0, 0.0 - (8 - 5) / 8, 0.25])
    assert torch.allclose(giou, expected)
    assert torch.allclose(elementwise_generalized_box_iou(a.expand(4, 4), b), expected)
    assert torch.allclose(elementwise_box_iou(a.expand(4, 4), b)[0], iou[0])


def test_degenerate_boxes_give_finite_values():
    point = torch.tensor([[1.0, 1.0, 1.0, 1.0]])
    iou, _ = pairwise_box_iou(point, point)
    assert iou.item() == 0.0
    assert torch.isfinite(generalized_box_iou(point, point)).all()


@pytest.mark.parametrize("x", [0.0, 1e-7, 0.3, 0.5, 1.0])
def test_inverse_sigmoid_inverts_sigmoid_within_eps(x):
    y = inverse_sigmoid(torch.tensor(x))
    assert torch.isfinite(y)
    if 1e-4 < x < 1 - 1e-4:
        assert torch.sigmoid(y).item() == pytest.approx(x, abs=1e-6)
