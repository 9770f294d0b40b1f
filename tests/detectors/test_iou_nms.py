"""Rotated BEV / 3D IoU against shapely and cod_eval's numpy IoU; rotated NMS against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from shapely.geometry import Polygon

from cod_detectors.ops.iou3d import (
    BoxShapeError,
    bev_corners,
    boxes_bev_iou,
    boxes_iou3d,
    boxes_nearest_bev_iou,
)
from cod_detectors.ops.nms import multiclass_nms, rotated_nms


def random_boxes(n: int, seed: int, spread: float = 6.0, dtype=torch.float64) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    b = torch.rand(n, 7, generator=g, dtype=torch.float64)
    b[:, :2] = (b[:, :2] - 0.5) * spread
    b[:, 2] = (b[:, 2] - 0.5) * 2
    b[:, 3:6] = b[:, 3:6] * 4 + 0.2
    b[:, 6] = (b[:, 6] - 0.5) * 4 * math.pi
    return b.to(dtype)


def shapely_bev_iou(a: torch.Tensor, b: torch.Tensor) -> np.ndarray:
    ca, cb = bev_corners(a.double()).numpy(), bev_corners(b.double()).numpy()
    out = np.zeros((len(ca), len(cb)))
    for i, p in enumerate(ca):
        pa = Polygon(p)
        for j, q in enumerate(cb):
            pb = Polygon(q)
            inter = pa.intersection(pb).area
            out[i, j] = inter / (pa.area + pb.area - inter)
    return out


def lidar_to_camera_for_eval(boxes: torch.Tensor) -> np.ndarray:
    """LiDAR (x, y, z, dx, dy, dz, yaw) → cod_eval camera boxes (x, y, z, h, w, l, ry).

    Camera axes: x_cam = -y, y_cam = -z (down), z_cam = x; bottom centre; ry = -yaw - π/2
    (heading (cos yaw, sin yaw) in LiDAR x-y is (-sin yaw, cos yaw) in camera x-z, which the
    devkit writes as (cos ry, -sin ry)).
    """
    b = boxes.double().numpy()
    return np.stack(
        [
            -b[:, 1],
            -(b[:, 2] - b[:, 5] / 2),
            b[:, 0],
            b[:, 5],
            b[:, 4],
            b[:, 3],
            -b[:, 6] - np.pi / 2,
        ],
        axis=1,
    )


def test_bev_iou_matches_shapely_on_random_boxes() -> None:
    a, b = random_boxes(60, 1), random_boxes(70, 2)
    iou = boxes_bev_iou(a, b).numpy()
    assert iou.shape == (60, 70)
    assert (iou > 0).sum() > 300  # the test exercises real overlaps
    np.testing.assert_allclose(iou, shapely_bev_iou(a, b), atol=1e-9)


def test_bev_iou_float32_matches_shapely() -> None:
    a, b = random_boxes(40, 3, dtype=torch.float32), random_boxes(40, 4, dtype=torch.float32)
    iou = boxes_bev_iou(a, b)
    assert iou.dtype == torch.float32
    np.testing.assert_allclose(iou.numpy(), shapely_bev_iou(a, b), atol=1e-6)


def test_bev_iou_properties() -> None:
    a = random_boxes(50, 5)
    iou = boxes_bev_iou(a, a)
    assert torch.equal(iou.diagonal(), torch.ones(50, dtype=iou.dtype))  # identical boxes = 1
    torch.testing.assert_close(iou, iou.T, atol=1e-12, rtol=0)  # symmetric
    assert float(iou.min()) >= 0.0 and float(iou.max()) <= 1.0
    # a rigid motion of both boxes leaves the IoU unchanged
    theta, shift = 0.7, torch.tensor([3.0, -2.0])
    c, s = math.cos(theta), math.sin(theta)
    moved = a.clone()
    moved[:, 0] = c * a[:, 0] - s * a[:, 1] + shift[0]
    moved[:, 1] = s * a[:, 0] + c * a[:, 1] + shift[1]
    moved[:, 6] = a[:, 6] + theta
    torch.testing.assert_close(boxes_bev_iou(moved, moved), iou, atol=1e-9, rtol=0)
    # a heading flipped by π is the same rectangle
    flipped = a.clone()
    flipped[:, 6] += math.pi
    torch.testing.assert_close(
        boxes_bev_iou(flipped, a).diagonal(), torch.ones(50, dtype=iou.dtype)
    )


def test_bev_iou_hand_cases() -> None:
    unit = torch.tensor([[0.0, 0, 0, 2, 2, 1, 0]])
    half = torch.tensor([[1.0, 0, 0, 2, 2, 1, 0]])  # overlap 1 x 2 = 2, union 6
    far = torch.tensor([[10.0, 0, 0, 2, 2, 1, 0]])
    diamond = torch.tensor([[0.0, 0, 0, 2, 2, 1, math.pi / 4]])  # octagon 8 (sqrt2 - 1)
    assert boxes_bev_iou(unit, half).item() == pytest.approx(1 / 3, abs=1e-6)
    assert boxes_bev_iou(unit, far).item() == 0.0
    octagon = 8 * (math.sqrt(2) - 1)
    assert boxes_bev_iou(unit, diamond).item() == pytest.approx(octagon / (8 - octagon), abs=1e-6)
    assert boxes_bev_iou(unit, far[:0]).shape == (1, 0)


def test_bev_and_3d_iou_match_cod_eval_within_1e_5() -> None:
    cod_eval_iou = pytest.importorskip("cod_eval.iou")
    a, b = random_boxes(50, 6, dtype=torch.float32), random_boxes(45, 7, dtype=torch.float32)
    ca, cb = lidar_to_camera_for_eval(a), lidar_to_camera_for_eval(b)
    bev = boxes_bev_iou(a, b).double().numpy()
    ref_bev = cod_eval_iou.iou_bev(ca, cb)
    assert (ref_bev > 0).sum() > 200
    assert np.abs(bev - ref_bev).max() <= 1e-5
    iou3d = boxes_iou3d(a, b).double().numpy()
    ref_3d = cod_eval_iou.iou_3d(ca, cb)
    assert (ref_3d > 0).sum() > 100
    assert np.abs(iou3d - ref_3d).max() <= 1e-5


def test_nearest_bev_iou_snaps_to_axes() -> None:
    box = torch.tensor([[0.0, 0, 0, 4, 2, 1, 0.0]])
    turned = torch.tensor([[0.0, 0, 0, 4, 2, 1, math.pi / 2 - 0.1]])  # nearer 90°: 2 x 4
    slight = torch.tensor([[0.0, 0, 0, 4, 2, 1, 0.3]])  # nearer 0°: 4 x 2
    assert boxes_nearest_bev_iou(box, slight).item() == pytest.approx(1.0)
    assert boxes_nearest_bev_iou(box, turned).item() == pytest.approx(4 / 12)


def test_iou_bad_input_is_a_clear_error() -> None:
    with pytest.raises(BoxShapeError, match=r"\(N, 7\)"):
        boxes_bev_iou(torch.zeros(3, 5), torch.zeros(2, 7))


def brute_force_nms(boxes: torch.Tensor, scores: torch.Tensor, thr: float) -> list[int]:
    iou = shapely_bev_iou(boxes, boxes)
    order = sorted(range(len(scores)), key=lambda i: (-float(scores[i]), i))
    keep: list[int] = []
    for i in order:
        if all(iou[i, k] <= thr for k in keep):
            keep.append(i)
    return keep


@pytest.mark.parametrize("thr", [0.01, 0.1, 0.5])
def test_rotated_nms_matches_brute_force(thr: float) -> None:
    boxes = random_boxes(120, 8, spread=15.0, dtype=torch.float32)
    scores = torch.rand(120, generator=torch.Generator().manual_seed(9))
    keep = rotated_nms(boxes, scores, thr)
    assert keep.dtype == torch.int64
    expected = brute_force_nms(boxes, scores, thr)
    assert keep.tolist() == expected
    assert 0 < len(expected) < 120


def test_rotated_nms_pre_and_post_max() -> None:
    boxes = random_boxes(80, 10, spread=12.0)
    scores = torch.rand(80, generator=torch.Generator().manual_seed(11))
    top = torch.argsort(scores, descending=True)[:30]
    expected = [int(top[i]) for i in brute_force_nms(boxes[top], scores[top], 0.2)]
    assert rotated_nms(boxes, scores, 0.2, pre_max_size=30).tolist() == expected
    assert (
        rotated_nms(boxes, scores, 0.2, pre_max_size=30, post_max_size=3).tolist() == expected[:3]
    )
    assert rotated_nms(boxes[:0], scores[:0], 0.2).numel() == 0


def test_multiclass_nms_is_nms_per_class() -> None:
    boxes = random_boxes(90, 12, spread=10.0)
    scores = torch.rand(90, generator=torch.Generator().manual_seed(13))
    labels = torch.randint(0, 3, (90,), generator=torch.Generator().manual_seed(14))
    keep = multiclass_nms(boxes, scores, labels, 0.1)
    expected = []
    for c in range(3):
        idx = (labels == c).nonzero().squeeze(1)
        expected += [int(idx[i]) for i in brute_force_nms(boxes[idx], scores[idx], 0.1)]
    expected.sort(key=lambda i: -float(scores[i]))
    assert keep.tolist() == expected
    # a box of another class is never suppressed: duplicates with different labels survive
    dup = torch.cat([boxes[:1], boxes[:1]])
    kept = multiclass_nms(dup, torch.tensor([0.9, 0.8]), torch.tensor([0, 1]), 0.1)
    assert kept.tolist() == [0, 1]
