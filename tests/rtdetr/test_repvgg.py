"""RepVGG fusion gives the training-time block's output (eval mode)."""

from __future__ import annotations

import torch

from cod_core.rtdetr import build_rtdetr
from cod_core.rtdetr.repvgg import RepVGGBlock


def _randomize_batch_norms(module: torch.nn.Module, g: torch.Generator) -> None:
    for m in module.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=g) * 0.5)
            m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
            m.weight.data.copy_(torch.randn(n, generator=g))
            m.bias.data.copy_(torch.randn(n, generator=g))


def test_fused_block_equals_training_block():
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    for act in ("silu", "relu", None):
        block = RepVGGBlock(in_channels=8, out_channels=12, act=act)
        _randomize_batch_norms(block, g)
        block.eval()
        x = torch.randn(2, 8, 9, 11, generator=g)
        with torch.no_grad():
            expected = block(x)
            block.fuse()
            got = block(x)
        assert block.fused is not None and not hasattr(block, "conv1")
        assert torch.allclose(got, expected, atol=1e-5), (got - expected).abs().max()


def test_fused_encoder_equals_unfused_encoder():
    """Whole-model fusion: every CSP block of the encoder gives the same feature maps.

    (Compared on the encoder output: downstream, top-k selection may reorder near-tied
    queries, which says nothing about the fusion.)
    """
    torch.manual_seed(0)
    model = build_rtdetr("tiny", num_classes=2)
    _randomize_batch_norms(model, torch.Generator().manual_seed(1))
    model.eval()
    images = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        before = model.encoder(model.backbone(images))
        model.fuse_repvgg()
        after = model.encoder(model.backbone(images))
        model(images)  # the fused model still runs end to end
    fused = [m for m in model.modules() if isinstance(m, RepVGGBlock)]
    assert fused and all(m.fused is not None for m in fused)
    for a, b in zip(before, after):
        scale = a.abs().max().item()
        assert (a - b).abs().max().item() <= 1e-5 * max(1.0, scale)
