"""Layer plans and parameter counts against the published RT-DETR figures."""

from __future__ import annotations

import pytest
import torch

from cod_core.rtdetr import PresetError, build_rtdetr, list_variants, resolve_config
from cod_core.rtdetr.backbone import FrozenBatchNorm2d, PResNet

# RT-DETR paper (Zhao et al. 2024), Table 2: #Params of RT-DETR-R18 / R34 / R50 on COCO
PUBLISHED_PARAMS = {"r18": 20e6, "r34": 31e6, "r50": 42e6}


def _count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@pytest.mark.parametrize("variant", ["r18", "r34", "r50"])
def test_parameter_count_within_3_percent_of_published(variant):
    n = _count(build_rtdetr(variant, num_classes=80))
    assert abs(n - PUBLISHED_PARAMS[variant]) / PUBLISHED_PARAMS[variant] < 0.03, n


def test_r18_layer_plan():
    model = build_rtdetr("r18", num_classes=80)
    assert len(model.decoder.layers) == 3
    assert model.backbone.out_channels == [128, 256, 512]
    assert model.decoder.query_selection.num_queries == 300
    assert model.decoder.num_denoising == 100
    stem = [m.conv.out_channels for m in model.backbone.stem]
    assert stem == [32, 32, 64]
    assert len(build_rtdetr("r50", num_classes=80).decoder.layers) == 6


def test_backbone_strides_channels_and_vd_shortcut():
    net = PResNet(depth=18).eval()
    with torch.no_grad():
        feats = net(torch.rand(1, 3, 96, 160))
    assert [tuple(f.shape[1:]) for f in feats] == [(128, 12, 20), (256, 6, 10), (512, 3, 5)]
    short = net.stages[1][0].short
    assert isinstance(short[0], torch.nn.AvgPool2d)
    assert short[1].conv.kernel_size == (1, 1) and short[1].conv.stride == (1, 1)
    r50 = PResNet(depth=50)
    assert r50.out_channels == [512, 1024, 2048]


def test_frozen_stages_and_norms():
    net = PResNet(depth=18, freeze_at=2, freeze_norm=True)
    assert not any(p.requires_grad for p in net.stem.parameters())
    assert not any(p.requires_grad for s in net.stages[:2] for p in s.parameters())
    assert all(p.requires_grad for p in net.stages[2].parameters())
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    assert any(isinstance(m, FrozenBatchNorm2d) for m in net.modules())


def test_presets_and_overrides():
    assert set(list_variants()) >= {"r18", "r34", "r50", "tiny"}
    config = resolve_config("tiny", num_queries=20, decoder={"nhead": 2})
    assert config["decoder"]["num_queries"] == 20 and config["decoder"]["nhead"] == 2
    model = build_rtdetr("tiny", num_classes=3, num_queries=20)
    assert model.decoder.query_selection.num_queries == 20
    with pytest.raises(PresetError, match="known"):
        build_rtdetr("r19")
    with pytest.raises(PresetError, match="nhead"):
        resolve_config("tiny", nhead=2)
    with pytest.raises(PresetError, match="no section"):
        resolve_config("tiny", not_an_option=1)
