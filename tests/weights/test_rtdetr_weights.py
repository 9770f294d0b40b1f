"""Official RT-DETR R18-vd (COCO) and PResNet18-vd (ImageNet) weights into our RT-DETR."""

from __future__ import annotations

import pytest
import torch

from cod_core.fusion import build_image_detector
from cod_core.rtdetr import build_rtdetr
from cod_core.weights import load_upstream_weights

COCO = "rtdetr_r18vd_coco"
BACKBONE = "rtdetr_presnet18vd_backbone_pretrained"

# ours -> upstream, one per renamed part
SPOT_CHECKS = {
    "backbone.stem.1.conv.weight": "backbone.conv1.conv1_2.conv.weight",
    "backbone.stages.0.0.short.conv.weight": "backbone.res_layers.0.blocks.0.short.conv.weight",
    "backbone.stages.2.0.short.1.norm.running_var": (
        "backbone.res_layers.2.blocks.0.short.conv.norm.running_var"
    ),
    "backbone.stages.3.1.branch2b.conv.weight": "backbone.res_layers.3.blocks.1.branch2b.conv.weight",
    "encoder.encoder.0.0.self_attn.in_proj_weight": (
        "encoder.encoder.0.layers.0.self_attn.in_proj_weight"
    ),
    "encoder.pan_blocks.1.conv3.norm.bias": "encoder.pan_blocks.1.conv3.norm.bias",
    "decoder.input_proj.2.1.weight": "decoder.input_proj.2.norm.weight",
    "decoder.query_selection.enc_bbox_head.layers.2.weight": "decoder.enc_bbox_head.layers.2.weight",
    "decoder.layers.2.cross_attn.sampling_offsets.bias": (
        "decoder.decoder.layers.2.cross_attn.sampling_offsets.bias"
    ),
    "decoder.score_heads.1.bias": "decoder.dec_score_head.1.bias",
    "decoder.bbox_heads.0.layers.1.weight": "decoder.dec_bbox_head.0.layers.1.weight",
    "decoder.query_pos_head.layers.0.weight": "decoder.query_pos_head.layers.0.weight",
}


@pytest.fixture(scope="module")
def coco_state(random_upstream_state) -> dict[str, torch.Tensor]:
    return random_upstream_state(COCO)


def test_coco_checkpoint_loads_every_tensor_of_r18(coco_state) -> None:
    model = build_rtdetr("r18", num_classes=80)
    assert not model.encoder.pos_embed_row_first  # our default
    report = load_upstream_weights(model, {"ema": {"module": coco_state}, "model": {}})
    assert report.complete, report.summary()
    assert report.entry == "ema.module" and report.checkpoint_kind == "RT-DETR full model"
    assert report.loaded == list(model.state_dict()) and not report.reinitialized
    ours = model.state_dict()
    for key, theirs in SPOT_CHECKS.items():
        torch.testing.assert_close(ours[key], coco_state[theirs], rtol=0, atol=0)
    # upstream-compatible mode switched on, and recorded for a rebuild
    assert model.encoder.pos_embed_row_first
    assert model.decoder.query_selection.topk_invalid_anchors
    assert model.config["encoder"]["pos_embed_row_first"] is True
    assert report.model_overrides == {
        "encoder": {"pos_embed_row_first": True},
        "decoder": {"topk_invalid_anchors": True},
    }
    rebuilt = build_rtdetr("r18", num_classes=80, **report.model_overrides)
    assert rebuilt.encoder.pos_embed_row_first
    assert rebuilt.decoder.query_selection.topk_invalid_anchors
    assert "upstream-compatible mode on" in report.summary()


def test_compat_mode_can_be_declined(coco_state) -> None:
    model = build_rtdetr("r18", num_classes=80)
    report = load_upstream_weights(model, {"model": coco_state}, upstream_compat=False)
    assert report.complete and report.entry == "model" and report.model_overrides == {}
    assert not model.encoder.pos_embed_row_first


def test_kitti_classes_reinitialize_the_class_heads(coco_state) -> None:
    model = build_rtdetr("kitti", num_classes=3)
    heads = [
        "decoder.denoising_class_embed.weight",
        "decoder.query_selection.enc_score_head.bias",
        "decoder.query_selection.enc_score_head.weight",
        *[f"decoder.score_heads.{i}.{p}" for i in range(3) for p in ("bias", "weight")],
    ]
    before = {k: model.state_dict()[k].clone() for k in heads}
    report = load_upstream_weights(model, {"model": coco_state}, source="rtdetr")
    assert report.complete, report.summary()
    assert report.reinitialized == sorted(heads)
    assert report.class_counts == (80, 3)
    assert len(report.loaded) == 533 - len(heads)
    text = report.summary()
    assert "Class head re-initialized: the checkpoint has 80 classes, the model 3" in text
    ours = model.state_dict()
    for key in heads:
        torch.testing.assert_close(ours[key], before[key], rtol=0, atol=0)
    torch.testing.assert_close(
        ours["decoder.bbox_heads.2.layers.2.bias"],
        coco_state["decoder.dec_bbox_head.2.layers.2.bias"],
    )


def test_converted_checkpoint_without_batchnorm_counters(coco_state) -> None:
    stripped = {k: v for k, v in coco_state.items() if not k.endswith("num_batches_tracked")}
    assert len(coco_state) - len(stripped) == 69  # as the fixture's README says
    model = build_rtdetr("r18", num_classes=80)
    report = load_upstream_weights(model, {"model": stripped})
    assert report.complete and not report.missing
    assert "69 BatchNorm num_batches_tracked counters absent upstream" in report.summary()


def test_imagenet_backbone_file_loads_the_backbone_only(random_upstream_state) -> None:
    upstream = random_upstream_state(BACKBONE)
    model = build_rtdetr("kitti", num_classes=3)
    decoder_before = model.decoder.state_dict()["layers.0.linear1.weight"].clone()
    report = load_upstream_weights(model, upstream)
    assert report.complete, report.summary()
    assert report.target == "rtdetr.backbone" and report.entry == ""
    assert report.checkpoint_kind == "RT-DETR PResNet backbone"
    assert report.loaded == list(model.backbone.state_dict())
    assert report.model_overrides == {} and not model.encoder.pos_embed_row_first
    torch.testing.assert_close(
        model.backbone.state_dict()["stem.0.conv.weight"], upstream["conv1.conv1_1.conv.weight"]
    )
    torch.testing.assert_close(
        model.backbone.state_dict()["stages.1.0.short.1.conv.weight"],
        upstream["res_layers.1.blocks.0.short.conv.conv.weight"],
    )
    torch.testing.assert_close(
        model.decoder.state_dict()["layers.0.linear1.weight"], decoder_before
    )
    # the PResNet module alone
    report = load_upstream_weights(model.backbone, upstream)
    assert report.complete and report.target == "backbone"


def test_image_detector_records_the_compat_mode_in_its_config(coco_state) -> None:
    detector = build_image_detector(preset="kitti", class_names=("Car", "Pedestrian", "Cyclist"))
    report = load_upstream_weights(detector, {"model": coco_state})
    assert report.target == "model" and report.complete
    assert detector.config["rtdetr"]["decoder"] == {"topk_invalid_anchors": True}
    assert detector.config["rtdetr_config"]["encoder"]["pos_embed_row_first"] is True
    rebuilt = build_image_detector(
        preset="kitti", class_names=("Car", "Pedestrian", "Cyclist"), **report.model_overrides
    )
    assert rebuilt.model.encoder.pos_embed_row_first
    assert rebuilt.model.decoder.query_selection.topk_invalid_anchors
