"""Contrastive denoising: group sizes, noise ranges, the attention mask, zero-object images."""

from __future__ import annotations

import torch
from torch import nn

from cod_core.rtdetr import build_criterion, build_rtdetr
from cod_core.rtdetr.attention_mask import build_self_attention_mask
from cod_core.rtdetr.box_ops import box_cxcywh_to_xyxy
from cod_core.rtdetr.denoising import build_denoising_queries, jitter_box_corners
from cod_core.rtdetr.targets import DetectionTarget

NUM_CLASSES = 5


def _targets(counts, g):
    out = []
    for n in counts:
        centres = torch.rand(n, 2, generator=g) * 0.2 + 0.4
        sizes = torch.rand(n, 2, generator=g) * 0.1 + 0.1
        labels = torch.randint(0, NUM_CLASSES, (n,), generator=g)
        out.append(DetectionTarget(boxes=torch.cat([centres, sizes], 1), labels=labels))
    return out


def _embed():
    return nn.Embedding(NUM_CLASSES + 1, 16, padding_idx=NUM_CLASSES)


def test_group_sizes_and_positive_indices():
    g = torch.Generator().manual_seed(0)
    targets = _targets([3, 0, 1], g)
    dn = build_denoising_queries(
        targets, num_classes=NUM_CLASSES, class_embed=_embed(), num_denoising=100
    )
    assert dn is not None
    meta = dn.meta
    assert meta.num_groups == 100 // 3 and meta.group_size == 6
    assert meta.num_queries == 6 * 33 == dn.content.shape[1] == dn.reference_logits.shape[1]
    assert dn.content.shape == (3, 198, 16)
    assert meta.positive_index[0].tolist() == [6 * k + j for k in range(33) for j in range(3)]
    assert meta.positive_index[1].numel() == 0
    assert meta.positive_index[2].tolist() == [6 * k for k in range(33)]
    # padded slots carry the "no class" label, whose embedding is zero
    assert (dn.labels[1] == NUM_CLASSES).all()
    assert torch.all(dn.content[1] == 0)
    # a batch maximum larger than num_denoising still gives one group
    many = build_denoising_queries(
        _targets([7], g), num_classes=NUM_CLASSES, class_embed=_embed(), num_denoising=5
    )
    assert many.meta.num_groups == 1 and many.meta.num_queries == 14


def test_corner_jitter_ranges():
    g = torch.Generator().manual_seed(1)
    boxes = torch.tensor([[0.5, 0.5, 0.2, 0.1]]).repeat(2000, 1)
    negative = torch.arange(2000) >= 1000
    corners = jitter_box_corners(boxes, negative, box_noise_scale=1.0, generator=g)
    shift = (corners - box_cxcywh_to_xyxy(boxes)).abs() / torch.tensor([0.1, 0.05, 0.1, 0.05])
    assert shift[:1000].max() < 1.0 and shift[:1000].min() >= 0.0
    assert shift[1000:].min() >= 1.0 - 1e-5 and shift[1000:].max() < 2.0
    assert 0.45 < shift[:1000].mean() < 0.55 and 1.45 < shift[1000:].mean() < 1.55
    half_scale = jitter_box_corners(boxes, negative, box_noise_scale=0.5, generator=g)
    assert (
        (half_scale - box_cxcywh_to_xyxy(boxes)).abs() / torch.tensor([0.1, 0.05, 0.1, 0.05])
    ).max() < 1.0


def test_positive_queries_stay_within_half_a_box_of_their_object():
    g = torch.Generator().manual_seed(1)
    targets = _targets([4], g)
    dn = build_denoising_queries(
        targets,
        num_classes=NUM_CLASSES,
        class_embed=_embed(),
        num_denoising=40,
        label_noise_ratio=0.0,
    )
    gt = box_cxcywh_to_xyxy(targets[0].boxes)
    half = (targets[0].boxes[:, 2:] / 2).repeat(1, 2)
    noised = box_cxcywh_to_xyxy(dn.reference_logits[0].sigmoid())
    for group in range(dn.meta.num_groups):
        start = group * dn.meta.group_size
        assert torch.all((noised[start : start + 4] - gt).abs() <= half + 1e-4)
    assert torch.equal(dn.labels[0], targets[0].labels.repeat(2 * dn.meta.num_groups))


def test_label_noise_flips_about_a_quarter():
    g = torch.Generator().manual_seed(2)
    targets = _targets([50, 50], g)
    big = nn.Embedding(1001, 8, padding_idx=1000)
    for t in targets:
        t.labels = torch.zeros_like(t.labels)
    dn = build_denoising_queries(
        targets, num_classes=1000, class_embed=big, num_denoising=1000, generator=g
    )
    flipped = (dn.labels != 0).float().mean().item()
    assert 0.2 < flipped < 0.3  # label_noise_ratio 0.5 -> flip probability 0.25


def test_attention_mask_blocks_leaks():
    group, groups, topk = 6, 4, 10
    mask = build_self_attention_mask(
        num_denoising=group * groups, denoising_group_size=group, num_topk=topk
    )
    dn = group * groups
    assert mask[dn:, :dn].all(), "matching queries must not see denoising queries"
    assert not mask[dn:, dn:].any()
    assert not mask[:dn, dn:].any(), "denoising queries may see the matching queries"
    for a in range(groups):
        for b in range(groups):
            block = mask[a * group : (a + 1) * group, b * group : (b + 1) * group]
            assert block.all() if a != b else not block.any()


def test_denoising_does_not_leak_into_topk_outputs_of_the_model():
    """Train mode: different ground truth (so different denoising queries) must not change
    the top-k queries' predictions."""
    torch.manual_seed(0)
    model = build_rtdetr("tiny", num_classes=3).train()
    images = torch.rand(2, 3, 64, 128)
    g = torch.Generator().manual_seed(3)
    a = [{"boxes": t.boxes, "labels": t.labels % 3} for t in _targets([2, 1], g)]
    b = [{"boxes": t.boxes, "labels": t.labels % 3} for t in _targets([4, 3], g)]
    out_a = model(images, a)
    out_b = model(images, b)
    assert out_a.denoising_meta.num_queries != out_b.denoising_meta.num_queries
    assert torch.allclose(out_a.decoder.logits, out_b.decoder.logits, atol=1e-5)
    assert torch.allclose(out_a.decoder.boxes, out_b.decoder.boxes, atol=1e-5)


def test_zero_object_images():
    g = torch.Generator().manual_seed(4)
    assert (
        build_denoising_queries(_targets([0, 0], g), num_classes=NUM_CLASSES, class_embed=_embed())
        is None
    )
    torch.manual_seed(0)
    model = build_rtdetr("tiny", num_classes=NUM_CLASSES).train()
    criterion = build_criterion("tiny", num_classes=NUM_CLASSES)
    images = torch.rand(2, 3, 64, 128)
    empty = [{"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.int64)}] * 2
    out = model(images, empty)
    assert out.denoising is None
    losses = criterion(out, empty)
    assert all(torch.isfinite(v) for v in losses.values())
    assert losses["loss_bbox"].item() == 0.0 and losses["loss_vfl"].item() > 0.0
    sum(losses.values()).backward()
    mixed = [empty[0], {"boxes": torch.tensor([[0.5, 0.5, 0.2, 0.2]]), "labels": torch.tensor([1])}]
    out = model(images, mixed)
    assert out.denoising is not None
    losses = criterion(out, mixed)
    assert all(torch.isfinite(v) for v in losses.values())
