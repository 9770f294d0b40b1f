"""PillarNet: dynamic pillar encoder vs a per-pillar reference, sparse 2D backbone vs dense convs
on a fully occupied grid, the kitti preset = OpenPCDet's kitti_models/pillarnet.yaml (parameter
count, key names and shapes through the explicit key map), train/eval smoke with either head,
empty cloud (overfit: test_overfit.py)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from cod_core.structures import collate
from cod_core.testing import toy_frames
from cod_detectors.models.dynamic_pillar_encoder import DynamicPillarEncoder
from cod_detectors.models.pillarnet import build, detector_spec
from cod_detectors.models.pillarnet_openpcdet_keys import (
    OPENPCDET_ONLY_KEYS,
    openpcdet_key_map,
    openpcdet_vfe_columns,
)
from cod_detectors.models.sparse_backbone2d import PillarSparseBackbone2d

CLASS_NAMES = ("Car", "Pedestrian", "Cyclist")


def _randomize_batch_norms(module: torch.nn.Module, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    for m in module.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.running_mean.copy_(torch.randn(m.num_features, generator=gen) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=gen) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=gen) + 0.5)
            m.bias.data.copy_(torch.randn(m.num_features, generator=gen) * 0.1)


def test_kitti_is_openpcdet_pillarnet_parameter_count() -> None:
    # OpenPCDet kitti_models/pillarnet.yaml, 10,994,792 parameters (the upstream_keys fixture);
    # derived layer by layer (conv weights + BN gamma/beta; conv biases only in the head):
    # encoder: Linear 7 → 32 (x, y, z, i + 3 centre offsets) 224 + BN 64            =       288
    # conv1: 2 × (9·32·32 + 64)                                                        =    18,560
    # conv2: 9·32·64 + 128 + 2 × (9·64·64 + 128)                                       =    92,544
    # conv3: 9·64·128 + 256 + 2 × (9·128·128 + 256)                                    =   369,408
    # conv4: 9·128·256 + 512 + 2 × (9·256·256 + 512)                                   = 1,476,096
    # conv5 (dense): 3 × (9·256·256 + 512)                                             = 1,771,008
    # neck: lateral 256·128 + 256; top 6 × (9·256·256 + 512); up 4·256·128 + 256;
    #       fuse 6 × (9·256·256 + 512)                                                 = 7,248,384
    # anchor head on 256 channels, 2 rotations × 3 classes = 6 anchors per cell:
    #       cls 256·18 + 18, box 256·42 + 42, direction 256·12 + 12                    =    18,504
    model = build("kitti", CLASS_NAMES)
    assert model.dense_head == "anchor"
    assert sum(p.numel() for p in model.parameters()) == 10_994_792
    assert sum(p.numel() for p in model.encoder.parameters()) == 288
    assert sum(p.numel() for p in model.backbone.parameters()) == 3_727_616
    assert sum(p.numel() for p in model.neck.parameters()) == 7_248_384
    assert sum(p.numel() for p in model.head.parameters()) == 18_504
    assert model.encoder.spatial_shape == [1600, 1408]
    assert model.head.feature_map_size == (200, 176)
    # the dataset's 0.1 m voxel height: OpenPCDet's z_offset = -3 + 0.1 / 2
    assert model.encoder.z_reference == pytest.approx(-2.95)


def _upstream_keys(shared_dir: Path) -> dict:
    path = shared_dir / "fixtures" / "upstream_keys" / "openpcdet_pillarnet_kitti.json"
    return json.loads(path.read_text(encoding="utf-8"))


def test_kitti_keys_and_shapes_equal_openpcdet(shared_dir: Path) -> None:
    upstream = _upstream_keys(shared_dir)
    model = build("kitti", CLASS_NAMES)
    key_map = openpcdet_key_map(model)
    state = model.state_dict()
    assert len(set(key_map.values())) == len(key_map)  # one-to-one
    expected = {k: v for k, v in upstream["keys"].items() if k not in OPENPCDET_ONLY_KEYS}
    assert set(key_map.values()) == set(expected)
    for ours, theirs in key_map.items():
        assert list(state[ours].shape) == expected[theirs], (ours, theirs)
    assert sum(p.numel() for p in model.parameters()) == upstream["source"]["num_parameters"]
    # the sparse-conv weights are in spconv 2's KRSC layout on both sides
    for theirs, layouts in upstream["source"]["sparse_conv_weight_keys"].items():
        ours = next(k for k, v in key_map.items() if v == theirs)
        assert list(state[ours].shape) == layouts["spconv2"]


def test_vfe_columns_map_to_openpcdet_feature_order() -> None:
    """OpenPCDet's DynamicPillarVFESimple2D concatenates [centre offsets, x, y, z, i]; ours
    [x, y, z, i, centre offsets]: a weight in its column order, permuted, gives our features."""
    encoder = build("kitti", CLASS_NAMES).encoder
    columns = openpcdet_vfe_columns(
        use_absolute_xyz=True, use_cluster_xyz=False, with_distance=False
    )
    assert columns == [3, 4, 5, 6, 0, 1, 2]
    points = torch.tensor([[10.03, -5.01, -1.2, 0.5], [10.04, -5.03, 0.3, 0.1]])
    centre = torch.tensor([10.025, -5.025, encoder.z_reference])  # pillar (200, 699)
    theirs_features = torch.cat([points[:, :3] - centre, points], dim=1)
    theirs_weight = torch.randn(32, 7)
    ours_features = torch.cat([points, points[:, :3] - centre], dim=1)
    torch.testing.assert_close(
        ours_features @ theirs_weight[:, columns].T, theirs_features @ theirs_weight.T
    )
    with pytest.raises(ValueError, match="cluster"):
        openpcdet_vfe_columns(use_absolute_xyz=True, use_cluster_xyz=True, with_distance=False)


def test_kitti_anchor_head_trains_and_decodes_on_a_small_grid() -> None:
    torch.manual_seed(0)
    small = {
        "point_cloud_range": [0.0, -6.4, -3.0, 12.8, 6.4, 1.0],
        "backbone_channels": [8, 8, 16, 16],
        "dense_channels": 16,
        "neck_num_filters": [16, 16],
        "neck_upsample_filters": [8, 8],
        "neck_layer_nums": [1, 1],
    }
    frames = toy_frames(2, seed=4, class_names=CLASS_NAMES)
    for f in frames:
        f.points = f.points[(f.points[:, 0] < 12.8) & (abs(f.points[:, 1]) < 6.4)]
    frames[1].points = frames[1].points[:0]
    batch = collate(frames, image_size=None)
    model = detector_spec().create("kitti", CLASS_NAMES, **small).train()
    assert model.head.feature_map_size == (32, 32)
    out = model(batch)
    assert set(out.losses) == {"loss_cls", "loss_box", "loss_dir"}
    sum(out.losses.values()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    assert len(out.detections) == 2 and len(out.detections[1]) == 0  # the empty cloud
    model.eval()
    with torch.no_grad():
        out = model(batch)
    assert len(out.detections[1]) == 0 and all(d.boxes.shape[1] == 7 for d in out.detections)
    with pytest.raises(ValueError, match="stride 8"):
        build("kitti", CLASS_NAMES, head={"feature_map_stride": 4})
    with pytest.raises(ValueError, match="decode table goes with the centre head"):
        build("kitti", CLASS_NAMES, **small, decode={"score_threshold": 0.2})


def _reference_pillar_features(
    encoder: DynamicPillarEncoder, points: list[torch.Tensor], *, crop_z: bool = True
) -> dict:
    """Per pillar (b, y, x): the encoder's single PFN layer applied point by point, then max
    (points outside the z range dropped when ``crop_z``)."""
    x_min, y_min, z_min, x_max, y_max, z_max = encoder.point_cloud_range
    vx, vy = encoder.voxel_size[:2]
    layer = encoder.pfn_layers[0]
    groups: dict[tuple[int, int, int], list[torch.Tensor]] = {}
    for b, cloud in enumerate(points):
        for p in cloud:
            x, y, z = float(p[0]), float(p[1]), float(p[2])
            if not (x_min <= x < x_max and y_min <= y < y_max):
                continue
            if crop_z and not z_min <= z < z_max:
                continue
            ix, iy = int((x - x_min) // vx), int((y - y_min) // vy)
            groups.setdefault((b, iy, ix), []).append(p)
    out = {}
    for (b, iy, ix), pts in groups.items():
        pts_t = torch.stack(pts)
        centre = torch.tensor(
            [(ix + 0.5) * vx + x_min, (iy + 0.5) * vy + y_min, (z_min + z_max) / 2]
        )
        xyz = pts_t[:, :3]
        feats = torch.cat([pts_t, xyz - centre, xyz - xyz.mean(dim=0)], dim=1)
        y = F.batch_norm(
            feats @ layer.linear.weight.T,
            layer.norm.running_mean,
            layer.norm.running_var,
            layer.norm.weight,
            layer.norm.bias,
            eps=layer.norm.eps,
        )
        out[(b, iy, ix)] = torch.relu(y).max(dim=0).values
    return out


def test_dynamic_pillar_encoder_matches_reference() -> None:
    torch.manual_seed(0)
    encoder = DynamicPillarEncoder(
        voxel_size=(0.5, 0.5), point_cloud_range=(0, -2, -1, 4, 2, 1), num_filters=(8,)
    )
    _randomize_batch_norms(encoder, seed=1)
    encoder.eval()
    gen = torch.Generator().manual_seed(2)
    clouds = [
        torch.cat(
            [
                torch.rand(300, 3, generator=gen) * torch.tensor([5.0, 5, 3])
                - torch.tensor([0.5, 2.5, 1.5]),
                torch.rand(300, 1, generator=gen),
            ],
            1,
        )
        for _ in range(2)
    ]
    clouds.append(torch.zeros((0, 4)))
    features, coords = encoder(clouds)
    reference = _reference_pillar_features(encoder, clouds)
    assert coords.dtype == torch.int32 and coords.shape == (len(reference), 3)
    keys = [tuple(c) for c in coords.tolist()]
    assert keys == sorted(keys) and set(keys) == set(reference)
    expected = torch.stack([reference[k] for k in keys])
    torch.testing.assert_close(features, expected, rtol=1e-5, atol=1e-5)


def test_encoder_can_keep_points_outside_the_z_range() -> None:
    """OpenPCDet crops KITTI clouds in x and y only: with keep_points_outside_z_range a point
    above or below the range still joins its pillar, with its own z in its features."""
    torch.manual_seed(0)
    options = {"voxel_size": (0.5, 0.5), "point_cloud_range": (0, -2, -1, 4, 2, 1)}
    encoder = DynamicPillarEncoder(**options, num_filters=(8,), keep_points_outside_z_range=True)
    cropping = DynamicPillarEncoder(**options, num_filters=(8,))
    cropping.load_state_dict(encoder.state_dict())
    _randomize_batch_norms(encoder, seed=1)
    encoder.eval()
    gen = torch.Generator().manual_seed(3)
    xyz = torch.rand(400, 3, generator=gen) * torch.tensor([4.0, 4, 4]) - torch.tensor([0, 2, 2])
    cloud = torch.cat([xyz, torch.rand(400, 1, generator=gen)], 1)
    assert ((cloud[:, 2] < -1) | (cloud[:, 2] >= 1)).sum() > 100
    features, coords = encoder([cloud])
    reference = _reference_pillar_features(encoder, [cloud], crop_z=False)
    keys = [tuple(c) for c in coords.tolist()]
    assert set(keys) == set(reference)
    torch.testing.assert_close(features, torch.stack([reference[k] for k in keys]))
    cropped = _reference_pillar_features(encoder, [cloud], crop_z=True)
    assert set(tuple(c) for c in cropping([cloud])[1].tolist()) == set(cropped)
    assert build("kitti", CLASS_NAMES).encoder.keep_points_outside_z_range


def test_dynamic_pillar_encoder_two_layers_and_gradients() -> None:
    encoder = DynamicPillarEncoder(
        voxel_size=(0.5, 0.5), point_cloud_range=(0, -2, -1, 4, 2, 1), num_filters=(8, 16)
    )
    cloud = torch.cat(
        [torch.rand(100, 2) * 4 - torch.tensor([0.0, 2.0]), torch.rand(100, 2) - 0.5], 1
    )
    features, coords = encoder([cloud])
    assert features.shape == (coords.shape[0], 16)
    features.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in encoder.parameters())
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        encoder([torch.zeros(5, 3)])


def _dense_reference(
    backbone: PillarSparseBackbone2d, grid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The sparse backbone as dense convs: on a fully occupied grid, submanifold and regular
    sparse convs equal dense convs with padding 1 (weights KRSC → OIHW)."""

    def block(seq, x, stride):
        conv, bn = seq[0], seq[1]
        weight = conv.weight.permute(0, 3, 1, 2)
        x = F.conv2d(x, weight, stride=stride, padding=1)
        x = F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, eps=bn.eps)
        return torch.relu(x)

    x = grid
    for seq in backbone.conv1:
        x = block(seq, x, 1)
    for stage in (backbone.conv2, backbone.conv3, backbone.conv4):
        for i, seq in enumerate(stage):
            x = block(seq, x, 2 if i == 0 else 1)
    return x, backbone.conv5(x)


def test_sparse_backbone_equals_dense_convs_on_full_grid() -> None:
    torch.manual_seed(0)
    backbone = PillarSparseBackbone2d(
        in_channels=4, grid_size=(32, 16), channels=(4, 6, 8, 8), dense_channels=8
    )
    _randomize_batch_norms(backbone, seed=3)
    backbone.eval()
    dense = torch.randn(2, 4, 16, 32)
    b, y, x = torch.meshgrid(torch.arange(2), torch.arange(16), torch.arange(32), indexing="ij")
    coords = torch.stack([b.flatten(), y.flatten(), x.flatten()], 1).int()
    features = dense.permute(0, 2, 3, 1).reshape(-1, 4)
    with torch.no_grad():
        x_conv4, x_conv5 = backbone(features, coords, 2)
        ref4, ref5 = _dense_reference(backbone, dense)
    assert x_conv4.shape == (2, 8, 2, 4) and x_conv5.shape == (2, 8, 1, 2)
    torch.testing.assert_close(x_conv4, ref4, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(x_conv5, ref5, rtol=1e-4, atol=1e-4)


def test_grid_must_be_a_multiple_of_16() -> None:
    with pytest.raises(ValueError, match="multiple of 16"):
        build("tiny", CLASS_NAMES, voxel_size=[0.15, 0.15])


def test_tiny_train_eval_and_empty_cloud() -> None:
    torch.manual_seed(0)
    frames = toy_frames(3, seed=4, class_names=CLASS_NAMES)
    frames[2].points = frames[2].points[:0]
    batch = collate(frames, image_size=None)
    model = detector_spec().create("tiny", CLASS_NAMES).train()
    out = model(batch)
    assert set(out.losses) == {"loss_heatmap", "loss_regression"}
    sum(out.losses.values()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    assert len(out.detections) == 3 and len(out.detections[2]) == 0
    model.eval()
    with torch.no_grad():
        out = model(batch)
    assert len(out.detections[2]) == 0 and all(d.boxes.shape[1] == 7 for d in out.detections)
    with pytest.raises(ValueError, match=r"batch.points\[0\]"):
        model(replace(batch, points=[torch.zeros(3, 5)] * 3))
