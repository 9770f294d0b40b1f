"""Centre-based ops: Gaussian heatmap targets, the centre box coder, CenterHead loss and decoding."""

from __future__ import annotations

import math

import pytest
import torch

from cod_detectors.models.center_head import CenterDecodeConfig, CenterHead
from cod_detectors.ops.center_coder import CenterBoxCoder, CenterCoderError
from cod_detectors.ops.heatmap import (
    HeatmapError,
    assign_center_targets,
    draw_gaussians,
    gaussian_kernel,
    gaussian_radius,
    heatmap_radius,
)

# KITTI CenterPoint geometry: 0.05 m voxels seen at stride 4 → 0.2 m cells.
KITTI_CODER = CenterBoxCoder(
    point_cloud_range=(0.0, -40.0, -3.0, 70.4, 40.0, 1.0),
    voxel_size=(0.05, 0.05, 0.1),
    feature_map_stride=4,
)


def _quadratic_root(a: float, b: float, c: float) -> float:
    """CenterNet's root ``(b + sqrt(b² - 4ac)) / 2`` (it divides by 2, not 2a)."""
    return (b + math.sqrt(b * b - 4 * a * c)) / 2


def _hand_radius(dx: float, dy: float, o: float) -> float:
    r1 = _quadratic_root(1, dx + dy, dx * dy * (1 - o) / (1 + o))
    r2 = _quadratic_root(4, 2 * (dx + dy), (1 - o) * dx * dy)
    r3 = _quadratic_root(4 * o, -2 * o * (dx + dy), (o - 1) * dx * dy)
    return min(r1, r2, r3)


def test_gaussian_radius_square_box_by_hand() -> None:
    # 10 x 10 cells, overlap 0.1: case 3 gives (-4 + sqrt(16 + 144)) / 2 = 4.3246, the smallest
    # (case 1: (20 + sqrt(400 - 4 * 81.82)) / 2 = 14.26; case 2: (40 + sqrt(160)) / 2 = 26.32).
    r = gaussian_radius(torch.tensor([10.0]), torch.tensor([10.0]), 0.1)
    assert float(r) == pytest.approx((-4 + math.sqrt(160)) / 2, abs=1e-5)
    assert int(heatmap_radius(torch.tensor([10.0]), torch.tensor([10.0]), 0.1, 2)) == 4


def test_gaussian_radius_kitti_car_and_min_radius() -> None:
    # Car 3.9 x 1.6 m and pedestrian 0.8 x 0.6 m on 0.2 m cells: 19.5 x 8 and 4 x 3 cells.
    boxes = torch.tensor(
        [[20.0, 0.0, -1.0, 3.9, 1.6, 1.56, 0.3], [10.0, 2.0, -1.0, 0.8, 0.6, 1.73, 0.0]]
    )
    sizes = KITTI_CODER.box_sizes(boxes)
    assert sizes.flatten().tolist() == pytest.approx([19.5, 8.0, 4.0, 3.0])
    radii = gaussian_radius(sizes[:, 0], sizes[:, 1], 0.1)
    assert radii.tolist() == pytest.approx(
        [_hand_radius(19.5, 8.0, 0.1), _hand_radius(4.0, 3.0, 0.1)], abs=1e-4
    )
    assert radii.tolist() == pytest.approx([5.2327, 1.4931], abs=1e-3)
    # truncated to 5, and the pedestrian's 1 raised to the minimum radius 2
    assert heatmap_radius(sizes[:, 0], sizes[:, 1], 0.1, 2).tolist() == [5, 2]
    assert heatmap_radius(sizes[:, 0], sizes[:, 1], 0.1, 0).tolist() == [5, 1]


def test_gaussian_radius_rejects_bad_overlap() -> None:
    with pytest.raises(HeatmapError, match="min_overlap"):
        gaussian_radius(torch.tensor([1.0]), torch.tensor([1.0]), 1.0)


def test_gaussian_kernel_values_by_hand() -> None:
    k = gaussian_kernel(2)  # sigma = 5 / 6, 2 sigma^2 = 25 / 18
    assert k.shape == (5, 5)
    assert float(k[2, 2]) == 1.0
    assert float(k[2, 3]) == pytest.approx(math.exp(-18 / 25), rel=1e-6)
    assert float(k[1, 3]) == pytest.approx(math.exp(-36 / 25), rel=1e-6)
    assert float(k[0, 0]) == pytest.approx(math.exp(-8 * 18 / 25), rel=1e-5)
    assert torch.equal(k, k.T) and torch.equal(k, k.flip(0))


def _reference_draw(heatmap: torch.Tensor, cls: int, x: int, y: int, radius: int) -> None:
    """CenterNet's slicing draw, one object at a time."""
    kernel = gaussian_kernel(radius)
    h, w = heatmap.shape[1:]
    left, right = min(x, radius), min(w - x, radius + 1)
    top, bottom = min(y, radius), min(h - y, radius + 1)
    window = heatmap[cls, y - top : y + bottom, x - left : x + right]
    patch = kernel[radius - top : radius + bottom, radius - left : radius + right]
    torch.maximum(window, patch, out=window)


def test_draw_gaussians_matches_reference_with_borders_and_overlaps() -> None:
    gen = torch.Generator().manual_seed(0)
    classes = torch.randint(0, 2, (12,), generator=gen)
    centers = torch.stack(
        [torch.randint(0, 17, (12,), generator=gen), torch.randint(0, 11, (12,), generator=gen)], 1
    )
    centers[0] = torch.tensor([0, 0])  # corner
    centers[1] = torch.tensor([16, 10])  # opposite corner
    radii = torch.randint(0, 5, (12,), generator=gen)
    radii[0], radii[1] = 4, 3
    ours = draw_gaussians(torch.zeros(2, 11, 17), classes, centers, radii)
    ref = torch.zeros(2, 11, 17)
    for c, (x, y), r in zip(classes.tolist(), centers.tolist(), radii.tolist()):
        _reference_draw(ref, c, x, y, r)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-6)
    assert bool((ours[classes, centers[:, 1], centers[:, 0]] == 1).all())


def test_assign_targets_single_car() -> None:
    box = torch.tensor([[20.1, -3.05, -0.9, 3.9, 1.6, 1.56, 0.4]])
    targets = assign_center_targets(
        [box, torch.zeros((0, 7))],
        [torch.tensor([0]), torch.zeros((0,), dtype=torch.int64)],
        coder=KITTI_CODER,
        num_classes=3,
    )
    h, w = KITTI_CODER.feature_map_size
    assert (h, w) == (400, 352) and targets.heatmap.shape == (2, 3, 400, 352)
    # centre (20.1 / 0.2, (40 - 3.05) / 0.2) = (100.5, 184.75) → cell (100, 184)
    assert targets.heatmap[0, 0, 184, 100] == 1.0
    assert int((targets.heatmap == 1).sum()) == 1 and float(targets.heatmap[1].sum()) == 0
    assert targets.heatmap[0, 1:].sum() == 0  # only the car channel
    # the radius-5 window: a cell 5 away is painted, 6 away is not
    assert targets.heatmap[0, 0, 184, 105] > 0 and targets.heatmap[0, 0, 184, 106] == 0
    assert targets.batch_index.tolist() == [0] and targets.cell_index.tolist() == [184 * w + 100]
    expected = [0.5, 0.75, -0.9, math.log(3.9), math.log(1.6), math.log(1.56)]
    expected += [math.cos(0.4), math.sin(0.4)]
    assert targets.codes[0].tolist() == pytest.approx(expected, abs=1e-4)


def test_assign_targets_skips_ignored_and_outside() -> None:
    boxes = torch.tensor(
        [
            [10.0, 0.0, -1.0, 3.9, 1.6, 1.5, 0.0],  # kept
            [20.0, 0.0, -1.0, 3.9, 1.6, 1.5, 0.0],  # ignore label
            [-5.0, 0.0, -1.0, 3.9, 1.6, 1.5, 0.0],  # behind the range
            [30.0, 45.0, -1.0, 3.9, 1.6, 1.5, 0.0],  # beside the range
        ]
    )
    targets = assign_center_targets(
        [boxes], [torch.tensor([2, -1, 0, 0])], coder=KITTI_CODER, num_classes=3
    )
    assert targets.labels.tolist() == [2]
    assert int((targets.heatmap == 1).sum()) == 1 and targets.heatmap[0, 2].max() == 1
    with pytest.raises(HeatmapError, match="sample 0"):
        assign_center_targets([boxes], [torch.tensor([0])], coder=KITTI_CODER, num_classes=3)


def test_coder_round_trip() -> None:
    gen = torch.Generator().manual_seed(3)
    n = 200
    boxes = torch.stack(
        [
            torch.rand(n, generator=gen) * 70.0,
            torch.rand(n, generator=gen) * 80.0 - 40.0,
            torch.rand(n, generator=gen) * 3 - 2.5,
            torch.rand(n, generator=gen) * 4 + 0.3,
            torch.rand(n, generator=gen) * 2 + 0.3,
            torch.rand(n, generator=gen) * 2 + 0.5,
            (torch.rand(n, generator=gen) * 2 - 1) * math.pi,
        ],
        dim=1,
    ).double()
    cells, codes = KITTI_CODER.encode(boxes)
    assert bool(KITTI_CODER.in_map(cells).all())
    assert bool(((codes[:, :2] >= 0) & (codes[:, :2] < 1)).all())
    decoded = KITTI_CODER.decode(cells, codes)
    torch.testing.assert_close(decoded[:, :6], boxes[:, :6], rtol=0, atol=1e-9)
    yaw_error = torch.remainder(decoded[:, 6] - boxes[:, 6] + math.pi, 2 * math.pi) - math.pi
    assert float(yaw_error.abs().max()) < 1e-9


def test_coder_rejects_bad_input() -> None:
    with pytest.raises(CenterCoderError, match="point_cloud_range"):
        CenterBoxCoder(point_cloud_range=(0, 0, 0, 1, 1), voxel_size=(1, 1), feature_map_stride=1)
    with pytest.raises(CenterCoderError, match=r"\(M, 7\)"):
        KITTI_CODER.encode(torch.zeros(3, 5))
    with pytest.raises(CenterCoderError, match="> 0"):
        KITTI_CODER.encode(torch.tensor([[1.0, 0, 0, 0, 1, 1, 0]]))


# A small head: 8 m x 6.4 m at 0.4 m cells → a 16 x 20 map.
SMALL_CODER = CenterBoxCoder(
    point_cloud_range=(0.0, -3.2, -3.0, 8.0, 3.2, 1.0), voxel_size=(0.1, 0.1), feature_map_stride=4
)


def _head(**decode: object) -> CenterHead:
    torch.manual_seed(0)
    return CenterHead(
        in_channels=8,
        num_classes=2,
        coder=SMALL_CODER,
        shared_channels=8,
        decode=CenterDecodeConfig(**decode) if decode else None,
    )


def _constructed_preds(
    boxes: torch.Tensor, labels: list[int], logit: float
) -> dict[str, torch.Tensor]:
    """Heatmap logits -10 except ``logit`` at each box's cell and ``logit - 1`` at its right
    neighbour, whose code decodes to the same box shifted by 0.4 m; codes from the coder."""
    h, w = SMALL_CODER.feature_map_size
    heat = torch.full((1, 2, h, w), -10.0)
    code = torch.zeros((1, 8, h, w))
    cells, codes = SMALL_CODER.encode(boxes)
    for (ix, iy), c, lab in zip(cells.tolist(), codes, labels):
        heat[0, lab, iy, ix] = logit
        code[0, :, iy, ix] = c
        heat[0, lab, iy, ix + 1] = logit - 1
        code[0, :, iy, ix + 1] = c  # same offsets one cell further: the box moved 0.4 m in x
    return {"heatmap": heat, "code": code}


BOXES = torch.tensor(
    [[2.1, -1.3, -0.8, 3.9, 1.6, 1.5, 0.3], [6.05, 1.7, -1.0, 0.8, 0.6, 1.7, -2.0]]
)


def test_head_decode_maxpool_peaks() -> None:
    head = _head(peak_extraction="maxpool", nms_iou_threshold=None, score_threshold=0.3)
    (det,) = head.decode(_constructed_preds(BOXES, [0, 1], logit=3.0))
    order = det.labels.argsort()
    assert len(det) == 2  # the weaker neighbours are not peaks
    assert det.labels[order].tolist() == [0, 1]
    torch.testing.assert_close(
        det.scores, torch.full((2,), torch.sigmoid(torch.tensor(3.0)).item())
    )
    torch.testing.assert_close(det.boxes[order], BOXES, rtol=0, atol=1e-5)


def test_head_decode_nms_without_peaks() -> None:
    preds = _constructed_preds(BOXES, [0, 1], logit=3.0)
    head = _head(peak_extraction="none", nms_iou_threshold=0.1, score_threshold=0.3)
    (det,) = head.decode(preds)
    # the neighbours (0.4 m shifts of the same boxes) overlap their peaks and are suppressed
    assert len(det) == 2
    torch.testing.assert_close(det.boxes[det.labels.argsort()], BOXES, rtol=0, atol=1e-5)
    # without either, the neighbours survive
    head = _head(peak_extraction="none", nms_iou_threshold=0.99, score_threshold=0.3)
    assert len(head.decode(preds)[0]) == 4
    with pytest.raises(ValueError, match="nms_iou_threshold"):
        CenterDecodeConfig(peak_extraction="none", nms_iou_threshold=None)


def test_head_decode_threshold_and_range() -> None:
    preds = _constructed_preds(BOXES, [0, 1], logit=3.0)
    head = _head(score_threshold=0.99)
    assert len(head.decode(preds)[0]) == 0
    head = _head(nms_iou_threshold=None, post_center_range=(0, -3.2, -3, 4, 3.2, 1))
    (det,) = head.decode(preds)
    assert det.labels.tolist() == [0]


def test_head_regression_loss_zero_at_targets_and_l1_otherwise() -> None:
    head = _head()
    targets = head.targets([BOXES], [torch.tensor([0, 1])])
    preds = _constructed_preds(BOXES, [0, 1], logit=3.0)
    losses = head.loss(preds, targets)
    assert float(losses["loss_regression"]) == pytest.approx(0.0, abs=1e-6)
    ix, iy = SMALL_CODER.encode(BOXES[:1])[0][0].tolist()
    preds["code"][0, 2, iy, ix] += 0.5  # z of the first box off by 0.5
    losses = head.loss(preds, targets)
    # L1 0.5 on one channel, divided by 2 objects, times loc_weight 2
    assert float(losses["loss_regression"]) == pytest.approx(0.5 / (2 + 1e-4) * 2.0, rel=1e-5)
    assert float(losses["loss_heatmap"]) > 0


def test_head_loss_gradients_and_shape_check() -> None:
    head = _head()
    features = torch.randn(2, 8, 16, 20)
    preds = head(features)
    assert preds["heatmap"].shape == (2, 2, 16, 20) and preds["code"].shape == (2, 8, 16, 20)
    losses = head.loss(
        preds,
        head.targets([BOXES, BOXES[:0]], [torch.tensor([0, 1]), torch.zeros(0, dtype=torch.int64)]),
    )
    sum(losses.values()).backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in head.parameters())
    with pytest.raises(ValueError, match="16, 20"):
        head(torch.randn(1, 8, 15, 20))
