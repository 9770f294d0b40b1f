"""CenterPoint: VoxelResBackBone8x (residual block vs dense convs, KITTI output grid), the kitti
plan's parameter count, train/eval smoke, empty cloud, geometry errors (overfit: test_overfit.py)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from cod_core.structures import collate
from cod_core.testing import toy_frames
from cod_detectors.models.backbone3d_res import SparseBasicBlock, VoxelResBackBone8x
from cod_detectors.models.centerpoint import build, detector_spec
from cod_detectors.ops.sparse import SparseConvTensor

CLASS_NAMES = ("Car", "Pedestrian", "Cyclist")


def test_kitti_parameter_count() -> None:
    # Derived layer by layer from OpenPCDet's KITTI plan (conv weights + BN gamma/beta; the
    # residual blocks' submanifold convs and the head's convs carry biases):
    # conv_input: 27·4·16 + 32                                                   =     1,760
    # conv1: 2 blocks × 2 × (27·16·16 + 16 + 32)                                  =    27,840
    # conv2: 27·16·32 + 64 + 2 × 2 × (27·32·32 + 32 + 64)                         =   124,864
    # conv3: 27·32·64 + 128 + 2 × 2 × (27·64·64 + 64 + 128)                       =   498,560
    # conv4: 27·64·128 + 256 + 2 × 2 × (27·128·128 + 128 + 256)                   = 1,992,448
    # conv_out: 3·128·128 + 256                                                   =    49,408
    # BEV: 9·256·128 + 256 + 5 × (9·128·128 + 256) + 4·128·256 + 512              = 1,165,312
    # head: shared 9·256·64 + 64 + 128; five branches (9·64·64 + 64 + 128 + 9·64·k + k)
    #       for k = 3 (heatmap), 2, 1, 3, 2                                       =   339,275
    model = build("kitti", CLASS_NAMES)
    assert sum(p.numel() for p in model.parameters()) == 4_199_467
    assert sum(p.numel() for p in model.backbone3d.parameters()) == 2_694_880
    assert sum(p.numel() for p in model.bev_backbone.parameters()) == 1_165_312
    assert sum(p.numel() for p in model.head.parameters()) == 339_275
    assert model.backbone3d.sparse_shape == [41, 1600, 1408]
    assert model.height_compression.num_bev_features == 256
    assert model.head.coder.feature_map_size == (400, 352)


def test_backbone_output_grid_on_kitti_sizes() -> None:
    torch.manual_seed(0)
    backbone = VoxelResBackBone8x(
        in_channels=4, grid_size=(1408, 1600, 40), channels=(4, 4, 4, 8), out_channels=8
    ).eval()
    assert backbone.output_spatial_shape() == [2, 200, 176]
    gen = torch.Generator().manual_seed(1)
    n = 400
    coords = torch.stack(
        [
            torch.zeros(n, dtype=torch.int64),
            torch.randint(0, 41, (n,), generator=gen),
            torch.randint(0, 1600, (n,), generator=gen),
            torch.randint(0, 1408, (n,), generator=gen),
        ],
        dim=1,
    ).unique(dim=0)
    with torch.no_grad():
        out = backbone(torch.randn(coords.shape[0], 4), coords, 1)
    assert out.spatial_shape == [2, 200, 176] and out.features.shape[1] == 8
    assert out.indices[:, 1].max() < 2 and out.indices[:, 2].max() < 200
    with pytest.raises(ValueError, match="too small"):
        VoxelResBackBone8x(in_channels=4, grid_size=(64, 64, 20))


def test_residual_block_equals_dense_convs_on_full_grid() -> None:
    torch.manual_seed(0)
    block = SparseBasicBlock(channels=3, ndim=3, indice_key="res").eval()
    gen = torch.Generator().manual_seed(2)
    for bn in (block.bn1, block.bn2):
        bn.running_mean.copy_(torch.randn(3, generator=gen) * 0.1)
        bn.running_var.copy_(torch.rand(3, generator=gen) + 0.5)
    dense = torch.randn(1, 3, 4, 5, 6)
    grid = torch.meshgrid(*(torch.arange(s) for s in (1, 4, 5, 6)), indexing="ij")
    coords = torch.stack([g.flatten() for g in grid], 1).int()
    x = SparseConvTensor(dense.permute(0, 2, 3, 4, 1).reshape(-1, 3), coords, [4, 5, 6], 1)

    def conv_bn(t, conv, bn):
        t = F.conv3d(t, conv.weight.permute(0, 4, 1, 2, 3), conv.bias, padding=1)
        return F.batch_norm(t, bn.running_mean, bn.running_var, bn.weight, bn.bias, eps=bn.eps)

    with torch.no_grad():
        out = block(x).dense()
        ref = torch.relu(
            conv_bn(torch.relu(conv_bn(dense, block.conv1, block.bn1)), block.conv2, block.bn2)
            + dense
        )
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-4)


def test_grid_and_stride_mismatch_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="feature_map_stride"):
        build("tiny", CLASS_NAMES, feature_map_stride=8)
    with pytest.raises(ValueError, match="centerpoint preset 'tiny'"):
        build("tiny", CLASS_NAMES, no_such_option=1)
    with pytest.raises(KeyError, match="no preset"):
        build("huge", CLASS_NAMES)


def test_tiny_train_eval_and_empty_cloud() -> None:
    torch.manual_seed(0)
    frames = toy_frames(3, seed=4, class_names=CLASS_NAMES)
    frames[0].points = frames[0].points[:0]
    batch = collate(frames, image_size=None)
    model = detector_spec().create("tiny", CLASS_NAMES).train()
    out = model(batch)
    assert set(out.losses) == {"loss_heatmap", "loss_regression"}
    sum(out.losses.values()).backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert len(out.detections) == 3 and len(out.detections[0]) == 0
    model.eval()
    with torch.no_grad():
        first, second = model(batch), model(batch)
    assert len(first.detections[0]) == 0
    for a, b in zip(first.detections, second.detections):
        assert torch.equal(a.boxes, b.boxes) and torch.equal(a.scores, b.scores)
