"""cod_core.geometry's rotated NMS and IoU: identical output to the previous per-kept-box loop
(kept here as the reference) on random boxes, the cod_detectors re-exports, and the one
axis-aligned IoU."""

from __future__ import annotations

import math

import pytest
import torch

import cod_core.geometry as geometry
from cod_core.geometry.aligned_iou import box_iou, generalized_box_iou, pairwise_box_iou
from cod_core.geometry.nms import multiclass_nms, rotated_nms, suppressing_pairs
from cod_core.geometry.rotated_iou import boxes_bev_intersection_paired, boxes_bev_iou


def _previous_rotated_nms(boxes, scores, thr, pre_max_size=None, post_max_size=None):
    """The implementation before the vectorized one: one pass per kept box, comparing it with
    the boxes still in play (exact IoU only where circumscribed circles meet)."""
    order = torch.sort(scores, descending=True, stable=True).indices
    if pre_max_size is not None:
        order = order[:pre_max_size]
    b = boxes[order][:, :7].to(torch.float64)
    remaining = torch.arange(order.numel())
    limit = order.numel() if post_max_size is None else post_max_size
    kept: list[int] = []
    while remaining.numel() and len(kept) < limit:
        current = int(remaining[0])
        kept.append(current)
        rest = remaining[1:]
        if rest.numel() == 0:
            break
        box, others = b[current], b[rest]
        iou = others.new_zeros(others.shape[0])
        reach = 0.5 * (torch.hypot(box[3], box[4]) + torch.hypot(others[:, 3], others[:, 4]))
        near = torch.hypot(others[:, 0] - box[0], others[:, 1] - box[1]) <= reach * (1 + 1e-9)
        idx = near.nonzero().squeeze(1)
        if idx.numel():
            cand = others[idx]
            inter = boxes_bev_intersection_paired(box.expand(idx.numel(), 7), cand)
            union = (box[3] * box[4]).abs() + (cand[:, 3] * cand[:, 4]).abs() - inter
            iou[idx] = torch.where(union > 0, inter / union.clamp(min=1e-300), 0.0 * inter)
        remaining = rest[iou <= thr]
    return order[torch.tensor(kept, dtype=torch.long)]


def _clustered_boxes(n: int, seed: int, clusters: int, dtype=torch.float32):
    """Detections as a head emits them: jittered copies around a few objects, random scores."""
    g = torch.Generator().manual_seed(seed)
    centres = torch.rand(clusters, 2, generator=g) * 40 - 20
    which = torch.randint(0, clusters, (n,), generator=g)
    boxes = torch.empty(n, 7, dtype=torch.float64)
    boxes[:, :2] = centres[which].double() + torch.randn(n, 2, generator=g).double() * 0.8
    boxes[:, 2] = torch.randn(n, generator=g).double() * 0.3
    boxes[:, 3:6] = torch.rand(n, 3, generator=g).double() * 3 + 0.5
    boxes[:, 6] = (torch.rand(n, generator=g).double() - 0.5) * 2 * math.pi
    return boxes.to(dtype), torch.rand(n, generator=g)


@pytest.mark.parametrize("thr", [0.0, 0.01, 0.1, 0.3, 0.7])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nms_identical_to_previous_implementation(thr: float, seed: int) -> None:
    boxes, scores = _clustered_boxes(600, seed, clusters=12)
    keep = rotated_nms(boxes, scores, thr)
    expected = _previous_rotated_nms(boxes, scores, thr)
    assert torch.equal(keep, expected)
    assert 12 <= keep.numel() < 600
    pre = rotated_nms(boxes, scores, thr, pre_max_size=200, post_max_size=25)
    assert torch.equal(pre, _previous_rotated_nms(boxes, scores, thr, 200, 25))


def test_nms_ties_float64_and_degenerate_thresholds() -> None:
    boxes, _ = _clustered_boxes(200, 5, clusters=4, dtype=torch.float64)
    scores = torch.round(torch.rand(200, generator=torch.Generator().manual_seed(6)) * 5) / 5
    for thr in (0.05, 0.5):
        assert torch.equal(
            rotated_nms(boxes, scores, thr), _previous_rotated_nms(boxes, scores, thr)
        )
    # negative threshold: everything overlaps "more", only the best box survives
    assert (
        rotated_nms(boxes, scores, -1.0).tolist()
        == _previous_rotated_nms(boxes, scores, -1.0).tolist()
    )
    assert rotated_nms(boxes, scores, 0.1, post_max_size=0).numel() == 0


def test_suppressing_pairs_are_the_iou_matrix_above_threshold() -> None:
    boxes, _ = _clustered_boxes(150, 7, clusters=5, dtype=torch.float64)
    pairs = suppressing_pairs(boxes, 0.2)
    iou = boxes_bev_iou(boxes, boxes)
    expected = torch.triu(iou > 0.2, diagonal=1).nonzero()
    assert pairs.numel() > 0 and torch.equal(pairs, expected)


def test_multiclass_nms_keeps_classes_apart() -> None:
    boxes, scores = _clustered_boxes(300, 8, clusters=6)
    labels = torch.randint(0, 3, (300,), generator=torch.Generator().manual_seed(9))
    keep = multiclass_nms(boxes, scores, labels, 0.1, post_max_size=40)
    expected = []
    for c in range(3):
        idx = (labels == c).nonzero().squeeze(1)
        expected.append(idx[_previous_rotated_nms(boxes[idx], scores[idx], 0.1)])
    merged = torch.cat(expected)
    merged = merged[torch.sort(scores[merged], descending=True, stable=True).indices][:40]
    assert torch.equal(keep, merged)


def test_detector_ops_reexport_the_core_geometry() -> None:
    from cod_detectors.ops import iou3d, nms

    assert nms.rotated_nms is rotated_nms and nms.multiclass_nms is multiclass_nms
    assert iou3d.boxes_bev_iou is boxes_bev_iou and iou3d.boxes_aligned_iou_2d is box_iou
    assert geometry.rotated_nms is rotated_nms and geometry.box_iou is box_iou


def test_one_aligned_iou_serves_rtdetr_and_the_anchor_assigner() -> None:
    from cod_core.rtdetr import box_ops
    from cod_detectors.ops.iou3d import boxes_nearest_bev, boxes_nearest_bev_iou

    assert box_ops.pairwise_box_iou is pairwise_box_iou
    assert box_ops.generalized_box_iou is generalized_box_iou
    a = torch.tensor([[0.0, 0.0, 2.0, 2.0], [1.0, 1.0, 3.0, 2.0]])
    b = torch.tensor([[1.0, 0.0, 3.0, 2.0]])
    # [0,2]² ∩ [1,3]x[0,2] = 2 (union 6); [1,3]x[1,2] lies inside b: 2 (union 4)
    torch.testing.assert_close(box_iou(a, b), torch.tensor([[2 / 6], [2 / 4]]))
    lidar = torch.tensor([[0.0, 0, 0, 4, 2, 1, 0.1], [1.0, 0, 0, 4, 2, 1, 1.5]])
    torch.testing.assert_close(
        boxes_nearest_bev_iou(lidar, lidar),
        box_iou(boxes_nearest_bev(lidar), boxes_nearest_bev(lidar)),
    )


def test_core_geometry_does_not_import_the_detectors() -> None:
    import subprocess
    import sys

    code = (
        "import sys, cod_core.geometry, cod_core.geometry.nms, cod_core.presets;"
        " assert not any(m.startswith('cod_detectors') for m in sys.modules), 'imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
