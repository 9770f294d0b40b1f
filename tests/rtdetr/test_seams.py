"""The seams COD's fusion uses: encode/decode, the target → annotation index map, top-k targets,
and what changes under torch.distributed (object count averaged, object-free batches run the
denoising graph zero-weighted)."""

from __future__ import annotations

import torch
import torch.distributed as dist

from cod_core.rtdetr import build_criterion, build_rtdetr
from cod_core.rtdetr.batch_adapter import rtdetr_targets
from cod_core.rtdetr.distributed import average_count
from cod_core.structures import collate
from cod_core.toy_data import toy_frames

NUM_CLASSES = 3


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_rtdetr("tiny", num_classes=NUM_CLASSES)


def test_forward_is_decode_of_encode() -> None:
    model = _model().eval()
    images = torch.rand(2, 3, 64, 128)
    with torch.no_grad():
        whole = model(images)
        feats = model.encode(images)
        split = model.decode(feats, image_size=(64, 128))
    assert len(feats) == 3 and all(f.shape[1] == model.hidden_dim for f in feats)
    torch.testing.assert_close(whole.logits, split.logits)
    torch.testing.assert_close(whole.boxes, split.boxes)
    assert split.image_size == (64, 128)


def test_targets_carry_the_annotation_rows_they_came_from() -> None:
    frames = toy_frames(2, seed=4, with_images=True, objects_per_frame=(4, 4))
    frames[0].annotations.labels[1] = -1  # ignored: not a target, but rows after it keep theirs
    batch = collate(frames, image_size=(192, 640))
    targets = rtdetr_targets(batch)
    for b, target in enumerate(targets):
        rows = target.annotation_index
        assert rows is not None and rows.dtype == torch.int64 and len(rows) == len(target)
        torch.testing.assert_close(target.labels, batch.targets[b].labels[rows])
        scale = torch.tensor([640, 192, 640, 192]) / batch.image_scale[b]
        cx, cy, w, h = (target.boxes * scale).unbind(-1)
        boxes = torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], dim=-1)
        torch.testing.assert_close(boxes, batch.targets[b].boxes2d[rows], atol=0.05, rtol=0)
    assert 1 not in targets[0].annotation_index.tolist()


def test_topk_targets_replace_only_the_topk_and_encoder_matching() -> None:
    model = _model().train()
    criterion = build_criterion("tiny", num_classes=NUM_CLASSES)
    images = torch.rand(1, 3, 64, 128)
    targets = [{"boxes": torch.tensor([[0.3, 0.5, 0.2, 0.4]]), "labels": torch.tensor([1])}]
    none = [{"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.int64)}]
    torch.manual_seed(1)
    out = model(images, targets)
    full = criterion(out, targets)
    unclaimed = criterion(out, targets, topk_targets=none)
    assert full["loss_bbox"] > 0 and full["loss_bbox_enc"] > 0
    assert unclaimed["loss_bbox"] == 0 and unclaimed["loss_bbox_enc"] == 0
    torch.testing.assert_close(unclaimed["loss_bbox_dn_0"], full["loss_bbox_dn_0"])


def test_object_free_batch_runs_the_denoising_graph_with_zero_weight() -> None:
    model = _model().train()
    model.decoder.pad_empty_denoising = True
    criterion = build_criterion("tiny", num_classes=NUM_CLASSES)
    empty = [{"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.int64)}] * 2
    out = model(torch.rand(2, 3, 64, 128), empty)
    assert out.denoising is not None and not out.denoising_meta.has_objects
    losses = criterion(out, empty)
    dn = {k: v for k, v in losses.items() if "_dn_" in k}
    assert dn and all(float(v.detach()) == 0.0 for v in dn.values())
    assert losses["loss_vfl"] > 0
    sum(losses.values()).backward()
    assert model.decoder.denoising_class_embed.weight.grad is not None


def test_under_torch_distributed_counts_are_averaged_and_empty_batches_pad(tmp_path) -> None:
    assert average_count(0, "cpu") == 1.0 and average_count(7, "cpu") == 7.0
    dist.init_process_group(
        "gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1
    )
    try:
        assert average_count(5, "cpu") == 5.0
        model = _model().train()  # pad_empty_denoising None: automatic under distributed
        empty = [{"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.int64)}]
        out = model(torch.rand(1, 3, 64, 128), empty)
        assert out.denoising is not None and not out.denoising_meta.has_objects
    finally:
        dist.destroy_process_group()
    out = model(torch.rand(1, 3, 64, 128), empty)
    assert out.denoising is None


def test_attention_mask_is_additive_and_absent_when_nothing_is_masked() -> None:
    from cod_core.rtdetr.decoder import _additive_mask

    assert _additive_mask(torch.zeros(4, 4, dtype=torch.bool), heads=2, dtype=torch.float32) is None
    assert _additive_mask(None, heads=2, dtype=torch.float32) is None
    bool_mask = torch.zeros(2, 3, 3, dtype=torch.bool)
    bool_mask[1, 0, 2] = True
    additive = _additive_mask(bool_mask, heads=2, dtype=torch.float32)
    assert additive.shape == (4, 3, 3)
    assert torch.isinf(additive[2:, 0, 2]).all() and additive[:2].eq(0).all()
    # the same attention as the bool mask
    attention = torch.nn.MultiheadAttention(8, 2, batch_first=True).eval()
    x = torch.randn(2, 3, 8)
    with torch.no_grad():
        expected, _ = attention(x, x, x, attn_mask=bool_mask.repeat_interleave(2, dim=0))
        got, _ = attention(x, x, x, attn_mask=additive)
    torch.testing.assert_close(got, expected)
