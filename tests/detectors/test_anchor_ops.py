"""Anchor generator, residual coder, direction bins, target assigner, losses, pillar encoder."""

from __future__ import annotations

import math

import pytest
import torch

from cod_detectors.models.pillar_scatter import PointPillarsScatter
from cod_detectors.models.vfe import MeanVFE, PillarVFE
from cod_detectors.ops.anchors import AnchorConfig, generate_anchors
from cod_detectors.ops.box_coders import (
    ResidualCoder,
    apply_direction,
    direction_targets,
    limit_period,
)
from cod_detectors.ops.losses import (
    add_sin_difference,
    sigmoid_focal_loss,
    weighted_cross_entropy_loss,
    weighted_smooth_l1_loss,
)
from cod_detectors.ops.target_assigner import AxisAlignedTargetAssigner

CAR = AnchorConfig(
    class_name="Car",
    sizes=((3.9, 1.6, 1.56),),
    rotations=(0.0, 1.57),
    bottom_heights=(-1.78,),
    matched_threshold=0.6,
    unmatched_threshold=0.45,
)
PED = AnchorConfig(
    class_name="Pedestrian",
    sizes=((0.8, 0.6, 1.73),),
    rotations=(0.0, 1.57),
    bottom_heights=(-0.6,),
    matched_threshold=0.5,
    unmatched_threshold=0.35,
)


def random_boxes(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    b = torch.rand(n, 7, generator=g, dtype=torch.float64)
    b[:, :3] = (b[:, :3] - 0.5) * 40
    b[:, 3:6] = b[:, 3:6] * 4 + 0.3
    b[:, 6] = (b[:, 6] - 0.5) * 2 * math.pi
    return b


def test_residual_coder_round_trip() -> None:
    coder = ResidualCoder()
    boxes, anchors = random_boxes(200, 0), random_boxes(200, 1)
    deltas = coder.encode(boxes, anchors)
    torch.testing.assert_close(coder.decode(deltas, anchors), boxes, atol=1e-9, rtol=0)
    torch.testing.assert_close(coder.encode(anchors, anchors), torch.zeros_like(anchors))
    # hand value: 1 m ahead of a 3 x 4 anchor is 1/5 of its diagonal
    a = torch.tensor([[0.0, 0, 0, 3, 4, 2, 0]])
    g = torch.tensor([[1.0, 0, 1, 6, 4, 2, 0.5]])
    expected = torch.tensor([[0.2, 0, 0.5, math.log(2), 0, 0, 0.5]])
    torch.testing.assert_close(coder.encode(g, a), expected)


def test_direction_bins_recover_the_heading() -> None:
    anchors = random_boxes(300, 2)
    boxes = random_boxes(300, 3)
    deltas = ResidualCoder().encode(boxes, anchors)
    bins = direction_targets(anchors, deltas, dir_offset=0.78539, num_bins=2)
    assert set(bins.unique().tolist()) == {0, 1}
    # a prediction that is right up to a flip by π gets its heading back from the bin
    flipped_yaw = boxes[:, 6] + math.pi * torch.randint(-2, 3, (300,)).double()
    yaw = apply_direction(flipped_yaw, bins, dir_offset=0.78539, num_bins=2)
    diff = limit_period(yaw - boxes[:, 6], 0.5, 2 * math.pi)
    assert diff.abs().max() < 1e-9
    # headings come back wrapped to [-π, π), like the centre-based detectors'
    assert yaw.min() >= -math.pi and yaw.max() < math.pi
    assert limit_period(torch.tensor([3 * math.pi / 2]), 0.5, math.pi).item() == pytest.approx(
        math.pi / 2 - math.pi
    )


def test_anchor_layout() -> None:
    anchors, cls = generate_anchors(
        [CAR, PED], point_cloud_range=[0, -4, -3, 8, 4, 1], feature_map_size=(3, 5)
    )
    assert anchors.shape == (3, 5, 4, 7)
    assert cls.tolist() == [0, 0, 1, 1]
    torch.testing.assert_close(
        anchors[0, :, 0, 0], torch.tensor([0.0, 2, 4, 6, 8])
    )  # edges included
    torch.testing.assert_close(anchors[:, 0, 0, 1], torch.tensor([-4.0, 0, 4]))
    assert anchors[0, 0, 0, 2].item() == pytest.approx(-1.78 + 1.56 / 2)
    assert anchors[0, 0, 2, 2].item() == pytest.approx(-0.6 + 1.73 / 2)
    assert anchors[0, 0, :, 6].tolist() == pytest.approx([0.0, 1.57, 0.0, 1.57])
    centred, _ = generate_anchors(
        [AnchorConfig(**{**CAR.__dict__, "align_center": True})],
        point_cloud_range=[0, -4, -3, 8, 4, 1],
        feature_map_size=(2, 4),
    )
    torch.testing.assert_close(centred[0, :, 0, 0], torch.tensor([1.0, 3, 5, 7]))


def assign(anchors: torch.Tensor, cls: torch.Tensor, gt: torch.Tensor, labels: torch.Tensor):
    return AxisAlignedTargetAssigner(configs=[CAR, PED]).assign_one(anchors, cls, gt, labels)


def test_target_assigner_hand_cases() -> None:
    # car anchors (3.9 x 1.6, yaw 0) at x = 0, 2, 4, ..., a pedestrian anchor at x = 20
    xs = torch.arange(0, 12, 2.0)
    car = torch.stack(
        [xs, 0 * xs, 0 * xs - 1, 3.9 + 0 * xs, 1.6 + 0 * xs, 1.56 + 0 * xs, 0 * xs], 1
    )
    ped = torch.tensor([[20.0, 0, 0, 0.8, 0.6, 1.73, 0]])
    anchors = torch.cat([car, ped])
    cls = torch.tensor([0] * 6 + [1])
    gt = torch.tensor(
        [
            [0.0, 0, -1, 3.9, 1.6, 1.56, 0.1],  # on anchor 0 (its nearest BEV box is anchor 0)
            [4.6, 0, -1, 3.9, 1.6, 1.56, 0.0],  # IoU 5.28/7.2 = 0.73 with anchor 2, 0.47 with 3
            [8.6, 0, -1, 3.9, 1.6, 1.56, 1.5],  # turned: IoU 2.56/9.92 = 0.26 at best (anchor 4)
            [20.0, 0, 0, 0.8, 0.6, 1.73, 0.0],  # an ignored object over the pedestrian anchor
        ]
    )
    labels, residuals, weights = assign(anchors, cls, gt, torch.tensor([0, 0, 0, -1]))
    # anchor 0 matches box 0; anchor 1 (IoU 0.32 with box 0) is background; anchor 2 is over
    # the car's matched 0.6; anchor 3 (0.47) lies between the thresholds: ignored; anchor 4 is
    # box 2's best anchor: a forced positive below 0.45; anchor 5 is background; the ignored
    # object leaves the pedestrian anchor negative.
    assert labels.tolist() == [1, 0, 1, -1, 1, 0, 0]
    assert weights.tolist() == [1, 0, 1, 0, 1, 0, 0]
    torch.testing.assert_close(residuals[0], torch.tensor([0, 0, 0, 0, 0, 0, 0.1]))
    torch.testing.assert_close(residuals[2, 0], torch.tensor(0.6 / math.hypot(3.9, 1.6)))
    torch.testing.assert_close(residuals[4, 6], torch.tensor(1.5))
    assert residuals[[1, 3, 5, 6]].abs().sum() == 0


def test_target_assigner_per_class_thresholds_and_empty() -> None:
    ped_anchors = torch.tensor([[0.0, 0, 0, 0.8, 0.6, 1.73, 0], [0.3, 0, 0, 0.8, 0.6, 1.73, 0]])
    gt = torch.tensor([[0.0, 0, 0, 0.8, 0.6, 1.73, 0]])
    cls = torch.tensor([1, 1])
    # anchor 1: IoU 0.5 / 1.1 = 0.4545 — over the pedestrian unmatched 0.35, below matched 0.5
    labels, _, _ = assign(ped_anchors, cls, gt, torch.tensor([1]))
    assert labels.tolist() == [2, -1]
    # the same box labelled as a car does not match pedestrian anchors at all
    labels, _, _ = assign(ped_anchors, cls, gt, torch.tensor([0]))
    assert labels.tolist() == [0, 0]
    labels, residuals, weights = assign(ped_anchors, cls, gt[:0], torch.zeros(0, dtype=torch.long))
    assert labels.tolist() == [0, 0] and weights.sum() == 0 and residuals.abs().sum() == 0


def test_focal_and_smooth_l1_losses() -> None:
    logits = torch.tensor([[2.0, -1.0]])
    targets = torch.tensor([[1.0, 0.0]])
    p = torch.sigmoid(logits)
    expected = torch.stack(
        [
            0.25 * (1 - p[0, 0]) ** 2 * -torch.log(p[0, 0]),
            0.75 * p[0, 1] ** 2 * -torch.log(1 - p[0, 1]),
        ]
    )[None]
    torch.testing.assert_close(sigmoid_focal_loss(logits, targets), expected)
    torch.testing.assert_close(
        sigmoid_focal_loss(logits, targets, torch.tensor([0.5])), expected * 0.5
    )
    preds = torch.tensor([[0.0, 0.05, 1.0]])
    zeros = torch.zeros(1, 3)
    beta = 1 / 9
    want = torch.tensor([[0.0, 0.5 * 0.05**2 / beta, 1.0 - 0.5 * beta]])
    torch.testing.assert_close(weighted_smooth_l1_loss(preds, zeros, beta=beta), want)
    torch.testing.assert_close(
        weighted_smooth_l1_loss(preds, zeros, beta=beta, code_weights=[1, 1, 2]).sum(),
        want[0, 1] + 2.0 - 0.5 * beta,
    )
    ce = weighted_cross_entropy_loss(torch.tensor([[[0.0, 0.0]]]), torch.tensor([[1]]))
    torch.testing.assert_close(ce, torch.tensor([[math.log(2)]]))


def test_sin_difference_is_blind_to_a_flip() -> None:
    a = torch.tensor([[0.0] * 6 + [0.3]])
    b = torch.tensor([[0.0] * 6 + [0.3 + math.pi]])
    pa, pb = add_sin_difference(a, b)
    torch.testing.assert_close(
        pa[0, 6] - pb[0, 6], torch.tensor(math.sin(-math.pi)), atol=1e-6, rtol=0
    )
    pa, pb = add_sin_difference(a, torch.zeros_like(a))
    assert (pa[0, 6] - pb[0, 6]).item() == pytest.approx(math.sin(0.3))


def test_pillar_vfe_point_features_and_scatter() -> None:
    vfe = PillarVFE(
        voxel_size=[1.0, 1.0, 4.0], point_cloud_range=[0, 0, -3, 4, 4, 1], num_filters=[8]
    )
    voxels = torch.zeros(1, 3, 4)
    voxels[0, 0] = torch.tensor([2.2, 1.4, 0.0, 0.5])
    voxels[0, 1] = torch.tensor([2.6, 1.8, 1.0, 0.1])
    coords = torch.tensor([[0, 0, 1, 2]])  # [b, z, y, x]
    captured = {}
    vfe.layers[0].linear.register_forward_hook(lambda m, i, o: captured.update(x=i[0]))
    vfe.eval()
    with torch.no_grad():
        out = vfe(voxels, torch.tensor([2]), coords)
    assert out.shape == (1, 8)
    x = captured["x"][0]
    torch.testing.assert_close(x[0, 4:7], torch.tensor([-0.2, -0.2, -0.5]))  # to the centroid
    torch.testing.assert_close(x[0, 7:10], torch.tensor([-0.3, -0.1, 1.0]))  # to (2.5, 1.5, -1)
    assert x[2].abs().sum() == 0  # padding zeroed
    mean = MeanVFE()(voxels, torch.tensor([2]))
    torch.testing.assert_close(mean, torch.tensor([[2.4, 1.6, 0.5, 0.3]]))
    bev = PointPillarsScatter(num_bev_features=8, grid_size=(4, 4))(out, coords, 2)
    assert bev.shape == (2, 8, 4, 4)
    torch.testing.assert_close(bev[0, :, 1, 2], out[0])
    assert bev.abs().sum() == pytest.approx(out.abs().sum().item())
