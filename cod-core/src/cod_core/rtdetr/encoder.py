"""RT-DETR hybrid encoder: per-level projection, AIFI on the coarsest map, CCFM fusion.

- Projection: a 1×1 conv + BN per backbone level to ``hidden_dim`` channels.
- AIFI (attention-based intra-scale feature interaction): ``num_encoder_layers`` post-norm
  transformer encoder layers (multi-head self-attention, FFN with GELU) on the flattened
  stride-32 map with a fixed 2D sine-cosine position embedding.
- CCFM (CNN-based cross-scale feature fusion): top-down (1×1 lateral conv, nearest ×2
  upsampling, concat, CSP block) then bottom-up (3×3 stride-2 conv, concat, CSP block).
  A CSP block splits into two 1×1 branches of ``expansion × hidden_dim`` channels, runs
  RepVGG units on one, adds them and projects back.

``forward(feats: list of (B, C_i, H_i, W_i)) -> list of (B, hidden_dim, H_i, W_i)``, finest
level first.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .repvgg import ConvNormLayer, RepVGGBlock, activation_layer

__all__ = ["CSPRepLayer", "HybridEncoder", "TransformerEncoderLayer", "sincos_position_embedding"]


def sincos_position_embedding(
    height: int, width: int, dim: int, temperature: float = 10000.0, *, row_first: bool = False
) -> Tensor:
    """Fixed 2D sine-cosine embedding ``(1, height * width, dim)`` in row-major (y, x) order.

    Channels are ``[sin(x ω), cos(x ω), sin(y ω), cos(y ω)]`` with ``dim / 4`` frequencies
    ``ω_k = temperature^(-k / (dim / 4))``; ``x, y`` are cell indices. ``row_first`` puts the
    row ``y`` in the first half, ``[sin(y ω), cos(y ω), sin(x ω), cos(x ω)]``: what upstream
    RT-DETR computes on square maps (its grid is built ``(w, h)`` with ``ij`` indexing, which
    scrambles non-square maps; this gives the unscrambled row-first layout there).
    """
    if dim % 4 != 0:
        raise ValueError(f"sine-cosine position embedding needs dim divisible by 4, got {dim}")
    quarter = dim // 4
    omega = 1.0 / (temperature ** (torch.arange(quarter, dtype=torch.float32) / quarter))
    ys, xs = torch.meshgrid(
        torch.arange(height, dtype=torch.float32),
        torch.arange(width, dtype=torch.float32),
        indexing="ij",
    )
    out_x = xs.reshape(-1, 1) * omega[None]
    out_y = ys.reshape(-1, 1) * omega[None]
    first, second = (out_y, out_x) if row_first else (out_x, out_y)
    return torch.cat([first.sin(), first.cos(), second.sin(), second.cos()], dim=1)[None]


class TransformerEncoderLayer(nn.Module):
    """Post-norm encoder layer: ``x = LN(x + MHA(x + pos, x + pos, x)); x = LN(x + FFN(x))``.

    ``forward(src (B, N, D), pos (1 or B, N, D) | None) -> (B, N, D)``.
    """

    def __init__(
        self,
        *,
        d_model: int,
        nhead: int,
        dim_feedforward: int,
        dropout: float = 0.0,
        activation: str = "gelu",
    ) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.activation = activation_layer(activation)

    def forward(self, src: Tensor, pos: Tensor | None = None) -> Tensor:
        q = k = src if pos is None else src + pos
        attended, _ = self.self_attn(q, k, value=src, need_weights=False)
        src = self.norm1(src + self.dropout1(attended))
        ffn = self.linear2(self.dropout(self.activation(self.linear1(src))))
        return self.norm2(src + self.dropout2(ffn))


class CSPRepLayer(nn.Module):
    """CSP block of RepVGG units: ``conv3(RepVGG^n(conv1(x)) + conv2(x))``.

    ``(B, in_channels, H, W) -> (B, out_channels, H, W)``; hidden width
    ``int(out_channels * expansion)``; ``conv3`` is identity when hidden == out.
    """

    def __init__(
        self,
        *,
        in_channels: int,
        out_channels: int,
        num_blocks: int = 3,
        expansion: float = 1.0,
        act: str = "silu",
    ) -> None:
        super().__init__()
        hidden = int(out_channels * expansion)
        self.conv1 = ConvNormLayer(
            in_channels=in_channels, out_channels=hidden, kernel_size=1, act=act
        )
        self.conv2 = ConvNormLayer(
            in_channels=in_channels, out_channels=hidden, kernel_size=1, act=act
        )
        self.bottlenecks = nn.Sequential(
            *[
                RepVGGBlock(in_channels=hidden, out_channels=hidden, act=act)
                for _ in range(num_blocks)
            ]
        )
        self.conv3: nn.Module = (
            ConvNormLayer(in_channels=hidden, out_channels=out_channels, kernel_size=1, act=act)
            if hidden != out_channels
            else nn.Identity()
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.conv3(self.bottlenecks(self.conv1(x)) + self.conv2(x))


class HybridEncoder(nn.Module):
    """The RT-DETR hybrid encoder (see the module docstring).

    Args:
        in_channels: backbone channels per level, finest first (R18: ``[128, 256, 512]``).
        feat_strides: their strides (``[8, 16, 32]``).
        hidden_dim: output channels of every level (256).
        nhead, dim_feedforward, dropout, enc_act: the AIFI layer (8, 1024, 0.0, "gelu").
        use_encoder_idx: levels that get AIFI (``[2]``: the stride-32 map).
        num_encoder_layers: AIFI layers per such level (1).
        pe_temperature: position-embedding temperature (10000).
        pos_embed_row_first: row coordinate in the first half of the position-embedding
            channels, as upstream RT-DETR (for its weights); default False (column first).
        expansion: CSP hidden width ratio (0.5 for R18/R34, 1.0 for R50).
        depth_mult: RepVGG units per CSP block = ``round(3 * depth_mult)``.
        act: CCFM activation ("silu").
    """

    def __init__(
        self,
        *,
        in_channels: list[int],
        feat_strides: list[int],
        hidden_dim: int = 256,
        nhead: int = 8,
        dim_feedforward: int = 1024,
        dropout: float = 0.0,
        enc_act: str = "gelu",
        use_encoder_idx: list[int] | tuple[int, ...] = (2,),
        num_encoder_layers: int = 1,
        pe_temperature: float = 10000.0,
        expansion: float = 1.0,
        depth_mult: float = 1.0,
        act: str = "silu",
        pos_embed_row_first: bool = False,
    ) -> None:
        super().__init__()
        if len(in_channels) != len(feat_strides):
            raise ValueError("HybridEncoder: in_channels and feat_strides must have equal length")
        self.in_channels = list(in_channels)
        self.feat_strides = list(feat_strides)
        self.hidden_dim = hidden_dim
        self.use_encoder_idx = list(use_encoder_idx)
        self.pe_temperature = pe_temperature
        self.pos_embed_row_first = bool(pos_embed_row_first)
        self.input_proj = nn.ModuleList(
            nn.Sequential(nn.Conv2d(c, hidden_dim, 1, bias=False), nn.BatchNorm2d(hidden_dim))
            for c in in_channels
        )
        self.encoder = nn.ModuleList(
            nn.ModuleList(
                TransformerEncoderLayer(
                    d_model=hidden_dim,
                    nhead=nhead,
                    dim_feedforward=dim_feedforward,
                    dropout=dropout,
                    activation=enc_act,
                )
                for _ in range(num_encoder_layers)
            )
            for _ in self.use_encoder_idx
        )
        num_blocks = round(3 * depth_mult)
        levels = len(in_channels)

        def csp() -> CSPRepLayer:
            return CSPRepLayer(
                in_channels=2 * hidden_dim,
                out_channels=hidden_dim,
                num_blocks=num_blocks,
                expansion=expansion,
                act=act,
            )

        self.lateral_convs = nn.ModuleList(
            ConvNormLayer(in_channels=hidden_dim, out_channels=hidden_dim, kernel_size=1, act=act)
            for _ in range(levels - 1)
        )
        self.fpn_blocks = nn.ModuleList(csp() for _ in range(levels - 1))
        self.downsample_convs = nn.ModuleList(
            ConvNormLayer(
                in_channels=hidden_dim, out_channels=hidden_dim, kernel_size=3, stride=2, act=act
            )
            for _ in range(levels - 1)
        )
        self.pan_blocks = nn.ModuleList(csp() for _ in range(levels - 1))
        self._pos_cache: dict[tuple[int, int, str, bool], Tensor] = {}

    def _position_embedding(self, h: int, w: int, device: torch.device) -> Tensor:
        key = (h, w, str(device), self.pos_embed_row_first)
        if key not in self._pos_cache:
            self._pos_cache[key] = sincos_position_embedding(
                h, w, self.hidden_dim, self.pe_temperature, row_first=self.pos_embed_row_first
            ).to(device)
        return self._pos_cache[key]

    def forward(self, feats: list[Tensor]) -> list[Tensor]:
        if len(feats) != len(self.in_channels):
            raise ValueError(
                f"HybridEncoder expects {len(self.in_channels)} feature levels, got {len(feats)}"
            )
        proj = [p(f) for p, f in zip(self.input_proj, feats)]
        for layers, level in zip(self.encoder, self.use_encoder_idx):
            b, c, h, w = proj[level].shape
            src = proj[level].flatten(2).transpose(1, 2)
            pos = self._position_embedding(h, w, src.device).to(src.dtype)
            for layer in layers:
                src = layer(src, pos)
            proj[level] = src.transpose(1, 2).reshape(b, c, h, w).contiguous()

        levels = len(proj)
        # top-down: inner[i] is the fused map of level i; laterals keep the 1×1-conv outputs
        laterals: list[Tensor] = [proj[-1]] * levels
        inner = proj[-1]
        for step, level in enumerate(range(levels - 1, 0, -1)):
            high = self.lateral_convs[step](inner)
            laterals[level] = high
            low = proj[level - 1]
            up = F.interpolate(high, size=low.shape[-2:], mode="nearest")
            inner = self.fpn_blocks[step](torch.cat([up, low], dim=1))
        outs = [inner]
        # bottom-up
        for step in range(levels - 1):
            down = self.downsample_convs[step](outs[-1])
            outs.append(self.pan_blocks[step](torch.cat([down, laterals[step + 1]], dim=1)))
        return outs
