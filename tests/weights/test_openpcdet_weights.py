"""OpenPCDet PointPillar / SECOND / PillarNet weights into our ``kitti`` presets."""

from __future__ import annotations

import json

import pytest
import torch

from cod_core.plugins import get_detector
from cod_core.weights import WeightsError, load_upstream_weights
from cod_detectors.models.pillarnet_openpcdet_keys import openpcdet_vfe_columns

KITTI_CLASSES = ("Car", "Pedestrian", "Cyclist")
FIXTURES = {
    "pointpillars": "openpcdet_pointpillar_kitti",
    "second": "openpcdet_second_kitti",
    "pillarnet": "openpcdet_pillarnet_kitti",
}


def _build(name: str, class_names=KITTI_CLASSES) -> torch.nn.Module:
    return get_detector(name).build("kitti", class_names=class_names)


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_state_loads_every_tensor(name, random_upstream_state) -> None:
    model = _build(name)
    upstream = random_upstream_state(FIXTURES[name])
    report = load_upstream_weights(model, {"model_state": upstream}, source="openpcdet")
    assert report.complete, report.summary()
    assert report.loaded == list(model.state_dict())
    assert report.ignored == ["global_step"] and not report.reinitialized
    assert report.entry == "model_state" and report.target == name
    ours = model.state_dict()
    # the first BN running variance, the class head, the last BEV deconvolution, by value
    first_bn = next(k for k in ours if k.endswith("running_var"))
    checks = {"head.conv_cls.weight": "dense_head.conv_cls.weight"}
    checks["head.conv_box.bias"] = "dense_head.conv_box.bias"
    last_up = {"pillarnet": "neck.top_up.0.weight"}.get(name, "backbone_2d.deblocks.1.0.weight")
    checks[last_up] = "backbone_2d.deblocks.1.0.weight"
    for key, theirs in checks.items():
        torch.testing.assert_close(ours[key], upstream[theirs], rtol=0, atol=0)
    their_bn = next(k for k in upstream if k.endswith("running_var"))
    torch.testing.assert_close(ours[first_bn], upstream[their_bn], rtol=0, atol=0)
    nbt = next(k for k in ours if k.endswith("num_batches_tracked"))
    their_nbt = next(k for k in upstream if k.endswith("num_batches_tracked"))
    assert ours[nbt].item() == upstream[their_nbt].item()


def test_pointpillars_blocks_shift_past_openpcdet_zero_pad(random_upstream_state) -> None:
    model = _build("pointpillars")
    upstream = random_upstream_state(FIXTURES["pointpillars"])
    load_upstream_weights(model, {"model_state": upstream})
    ours = model.state_dict()
    for b, i in ((0, 0), (1, 3), (2, 15)):
        torch.testing.assert_close(
            ours[f"backbone_2d.blocks.{b}.{i}.weight"],
            upstream[f"backbone_2d.blocks.{b}.{i + 1}.weight"],
            rtol=0,
            atol=0,
        )
    torch.testing.assert_close(
        ours["vfe.layers.0.linear.weight"], upstream["vfe.pfn_layers.0.linear.weight"]
    )


def test_pillarnet_encoder_columns_are_reordered(random_upstream_state) -> None:
    model = _build("pillarnet")
    upstream = random_upstream_state(FIXTURES["pillarnet"])
    load_upstream_weights(model, {"model_state": upstream})
    columns = openpcdet_vfe_columns(
        use_absolute_xyz=True, use_cluster_xyz=False, with_distance=False
    )
    theirs = upstream["vfe.pfn_layers.0.linear.weight"]
    ours = model.state_dict()["encoder.pfn_layers.0.linear.weight"]
    torch.testing.assert_close(ours, theirs[:, columns], rtol=0, atol=0)
    assert not torch.equal(ours, theirs)  # the reorder did something
    torch.testing.assert_close(
        model.state_dict()["neck.fuse.1.0.weight"], upstream["backbone_2d.blocks.0.4.weight"]
    )


def test_second_spconv1_checkpoint_needs_its_layout(random_upstream_state, upstream_keys) -> None:
    sparse = upstream_keys(FIXTURES["second"])["source"]["sparse_conv_weight_keys"]
    upstream = random_upstream_state(FIXTURES["second"], layout="spconv1")
    model = _build("second")
    report = load_upstream_weights(model, {"model_state": upstream})
    assert {m.key for m in report.shape_mismatched} == set(sparse)
    assert "spconv_layout='spconv1'" in report.summary()
    for layout in ("spconv1", "auto"):
        model = _build("second")
        report = load_upstream_weights(model, {"model_state": upstream}, spconv_layout=layout)
        assert report.complete, report.summary()
        assert "spconv 1.x (RSCK)" in report.summary()
        ours = model.state_dict()
        for key in ("backbone_3d.conv_input.0.weight", "backbone_3d.conv4.2.0.weight"):
            # RSCK (k, k, k, in, out) -> KRSC (out, k, k, k, in), as OpenPCDet's permute(4, 0, 1, 2, 3)
            torch.testing.assert_close(ours[key], upstream[key].permute(4, 0, 1, 2, 3))


def test_second_spconv2_native_checkpoint(random_upstream_state) -> None:
    krsc = random_upstream_state(FIXTURES["second"])
    native = random_upstream_state(FIXTURES["second"], layout="spconv2_native")
    for layout in ("spconv2_native", "auto"):
        model = _build("second")
        report = load_upstream_weights(model, {"model_state": native}, spconv_layout=layout)
        assert report.complete, report.summary()
        key = "backbone_3d.conv2.1.0.weight"  # 32 -> 32: RSKC and RSCK have one shape
        torch.testing.assert_close(model.state_dict()[key], krsc[key], rtol=0, atol=0)


def test_ambiguous_sparse_layout_is_refused_under_auto(random_upstream_state) -> None:
    upstream = random_upstream_state(FIXTURES["second"], layout="spconv1")
    # only in == out sparse layers left: RSCK and RSKC cannot be told apart by shape
    keep = {k: v for k, v in upstream.items() if not k.startswith("backbone_3d.conv_input")}
    keep = {
        k: v
        for k, v in keep.items()
        if not (
            k.startswith(("backbone_3d.conv2.0.", "backbone_3d.conv3.0.", "backbone_3d.conv_out"))
        )
    }
    with pytest.raises(WeightsError, match="spconv_layout="):
        load_upstream_weights(_build("second"), {"model_state": keep}, spconv_layout="auto")


def test_class_count_difference_reinitializes_the_anchor_head(random_upstream_state) -> None:
    model = _build("pointpillars", class_names=("Car",))
    before = {k: v.clone() for k, v in model.state_dict().items() if k.startswith("head.")}
    upstream = random_upstream_state(FIXTURES["pointpillars"])
    report = load_upstream_weights(model, {"model_state": upstream})
    assert report.complete
    assert set(report.reinitialized) == set(before)  # conv_cls, conv_box, conv_dir_cls
    assert report.class_counts == (3, 1)
    assert "Class head re-initialized: the checkpoint has 3 classes, the model 1" in (
        report.summary()
    )
    after = model.state_dict()
    for key, value in before.items():
        torch.testing.assert_close(after[key], value, rtol=0, atol=0)
    torch.testing.assert_close(
        after["vfe.layers.0.linear.weight"], upstream["vfe.pfn_layers.0.linear.weight"]
    )


def test_missing_unexpected_mismatched_and_strict_shapes(random_upstream_state) -> None:
    upstream = random_upstream_state(FIXTURES["second"])
    del upstream["backbone_2d.deblocks.1.1.running_mean"]
    upstream["dense_head.extra_head.weight"] = torch.zeros(3)
    upstream["backbone_2d.blocks.1.1.weight"] = torch.zeros(256, 256, 3, 3)
    model = _build("second")
    before = model.state_dict()["backbone_2d.blocks.1.0.weight"].clone()
    with pytest.raises(WeightsError, match="strict_shapes"):
        load_upstream_weights(model, {"model_state": upstream}, strict_shapes=True)
    torch.testing.assert_close(model.state_dict()["backbone_2d.blocks.1.0.weight"], before)
    assert not torch.equal(
        model.state_dict()["head.conv_cls.weight"], upstream["dense_head.conv_cls.weight"]
    )  # nothing was loaded by the refused call
    report = load_upstream_weights(model, {"model_state": upstream})
    assert report.missing == ["backbone_2d.deblocks.1.1.running_mean"]
    assert report.unexpected == ["dense_head.extra_head.weight"]
    assert [m.key for m in report.shape_mismatched] == ["backbone_2d.blocks.1.0.weight"]
    assert report.shape_mismatched[0].upstream_shape == (256, 256, 3, 3)
    assert not report.complete
    logged = json.loads(json.dumps(report.as_dict()))
    assert logged["shape_mismatched"][0]["upstream_shape"] == [256, 256, 3, 3]
    assert logged["missing"] == report.missing and logged["complete"] is False
    torch.testing.assert_close(model.state_dict()["backbone_2d.blocks.1.0.weight"], before)
    text = report.summary()
    assert "Missing: 1 (backbone_2d.deblocks.1.1.running_mean)" in text
    assert "dense_head.extra_head.weight" in text and "[256, 256, 3, 3]" in text


def test_openpcdet_weights_for_a_detector_without_a_map(random_upstream_state) -> None:
    model = get_detector("centerpoint").build("kitti", class_names=KITTI_CLASSES)
    with pytest.raises(WeightsError, match=r"centerpoint.*no OpenPCDet key map"):
        load_upstream_weights(model, {"model_state": random_upstream_state(FIXTURES["second"])})
