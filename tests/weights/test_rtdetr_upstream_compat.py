"""RT-DETR's upstream-compatible mode: (a) the AIFI position-embedding layout, (b) the top-k
query selection with invalid anchors. Defaults unchanged."""

from __future__ import annotations

import torch

from cod_core.rtdetr import build_rtdetr
from cod_core.rtdetr.encoder import sincos_position_embedding
from cod_core.rtdetr.query_selection import QuerySelection
from cod_core.weights import set_rtdetr_upstream_compat


def _upstream_layout(width: int, height: int, dim: int, temperature: float) -> torch.Tensor:
    """Upstream's construction as the issue describes it: the grid built ``(w, h)`` with
    ``ij`` indexing, flattened, then ``[sin w, cos w, sin h, cos h]`` (called with ``(w, h)``)."""
    grid_w, grid_h = torch.meshgrid(
        torch.arange(width, dtype=torch.float32),
        torch.arange(height, dtype=torch.float32),
        indexing="ij",
    )
    quarter = dim // 4
    omega = 1.0 / temperature ** (torch.arange(quarter, dtype=torch.float32) / quarter)
    out_w = grid_w.flatten()[:, None] @ omega[None]
    out_h = grid_h.flatten()[:, None] @ omega[None]
    return torch.cat([out_w.sin(), out_w.cos(), out_h.sin(), out_h.cos()], dim=1)[None]


def test_row_first_embedding_equals_upstream_on_square_maps() -> None:
    for size, dim in ((5, 16), (20, 256)):
        upstream = _upstream_layout(size, size, dim, 10000.0)
        row_first = sincos_position_embedding(size, size, dim, 10000.0, row_first=True)
        torch.testing.assert_close(row_first, upstream, rtol=0, atol=0)
        ours = sincos_position_embedding(size, size, dim, 10000.0)
        assert not torch.equal(ours, upstream)
        half = dim // 2  # our default is the same numbers with the halves swapped
        torch.testing.assert_close(
            ours, torch.cat([upstream[..., half:], upstream[..., :half]], -1)
        )


def test_row_first_on_a_non_square_map_puts_the_row_first() -> None:
    h, w, dim = 6, 20, 16
    emb = sincos_position_embedding(h, w, dim, row_first=True)[0]
    omega = 1.0 / 10000.0 ** (torch.arange(4, dtype=torch.float32) / 4)
    row, col = 4, 13
    token = emb[row * w + col]  # row-major tokens
    torch.testing.assert_close(token[:4], torch.sin(row * omega))
    torch.testing.assert_close(token[8:12], torch.sin(col * omega))
    # upstream's own grid scrambles this map (the known bug): not what we reproduce
    assert not torch.equal(_upstream_layout(w, h, dim, 10000.0)[0], emb)


def test_encoder_uses_the_layout_it_is_set_to() -> None:
    model = build_rtdetr("tiny", num_classes=3)
    assert not model.encoder.pos_embed_row_first
    default = model.encoder._position_embedding(4, 4, torch.device("cpu"))
    model.encoder.pos_embed_row_first = True
    compat = model.encoder._position_embedding(4, 4, torch.device("cpu"))
    torch.testing.assert_close(compat, sincos_position_embedding(4, 4, 64, row_first=True))
    assert not torch.equal(default, compat)


def _selection_preferring_invalid_anchors(topk_invalid_anchors: bool) -> QuerySelection:
    """A query selection whose class score is highest where the memory is zero, i.e. at the
    invalid anchors (the memory is zeroed there): ``enc_output`` = identity + ``e``, then the
    layer norm; the score head points along ``LN(e)``."""
    torch.manual_seed(0)
    d = 8
    selection = QuerySelection(
        hidden_dim=d,
        num_classes=2,
        num_queries=4,
        grid_size=0.5,
        eps=0.1,
        topk_invalid_anchors=topk_invalid_anchors,
    )
    e = torch.randn(d)
    with torch.no_grad():
        selection.enc_output[0].weight.copy_(torch.eye(d))
        selection.enc_output[0].bias.copy_(e)
        selection.enc_score_head.weight.zero_()
        selection.enc_score_head.weight[0] = selection.enc_output[1](e)
        selection.enc_score_head.bias.zero_()
    return selection


def test_topk_masks_invalid_anchors_by_default_and_not_in_compat_mode() -> None:
    # a 4×4 level (side 0.5: all valid for eps 0.1) and a 1×1 level (side 1.0: invalid)
    shapes = [(4, 4), (1, 1)]
    memory = torch.randn(1, 17, 8)
    with torch.no_grad():
        ours = _selection_preferring_invalid_anchors(False)(memory, shapes)
        upstream = _selection_preferring_invalid_anchors(True)(memory, shapes)
    assert 16 not in ours.index[0].tolist()
    assert torch.isfinite(ours.reference_logits).all()
    assert upstream.index[0, 0].item() == 16  # the invalid anchor wins the top-k
    assert torch.isinf(upstream.reference_logits[0, 0]).all()  # its +inf box logit
    assert torch.equal(upstream.boxes[0, 0], torch.ones(4))
    # the valid anchors are chosen alike in both modes
    assert ours.index[0, :3].tolist() == upstream.index[0, 1:].tolist()


def test_compat_model_with_invalid_anchors_in_the_topk_stays_finite() -> None:
    model = build_rtdetr("tiny", num_classes=3, decoder={"anchor_eps": 0.05}).eval()
    selection = model.decoder.query_selection
    d = model.hidden_dim
    e = torch.randn(d, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        selection.enc_output[0].weight.copy_(torch.eye(d))
        selection.enc_output[0].bias.copy_(e)
        selection.enc_score_head.weight.zero_()
        selection.enc_score_head.weight[0] = selection.enc_output[1](e)
    images = torch.rand(1, 3, 128, 384, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        default = model(images)
        set_rtdetr_upstream_compat(model)
        compat = model(images)
    chosen_invalid = (compat.encoder.boxes[0, 0] == 1.0).all(-1)
    assert chosen_invalid.sum() > 0
    assert not (default.encoder.boxes[0, 0] == 1.0).all(-1).any()
    for out in (default, compat):
        assert torch.isfinite(out.logits).all() and torch.isfinite(out.boxes).all()
        assert ((out.boxes >= 0) & (out.boxes <= 1)).all()
