"""Decoder self-attention masks for the query layout ``[denoising | top-k | extra]``.

Masks are bool, True = "may not attend" (the ``nn.MultiheadAttention`` convention); row =
query, column = key. Rules, in every policy:

- top-k queries never see denoising queries (no leak of ground truth into matching);
- a denoising group sees itself and the top-k queries, never another group;
- denoising and extra queries never see each other;
- padded extra queries are seen by nobody (each still sees itself, so no row is empty).

Between top-k and extra queries the policy decides (see :class:`~.outputs.ExtraQueries`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from .outputs import EXTRA_QUERY_POLICIES

__all__ = ["build_self_attention_mask"]


def build_self_attention_mask(
    *,
    num_denoising: int,
    denoising_group_size: int,
    num_topk: int,
    num_extra: int = 0,
    extra_valid: Tensor | None = None,
    policy: str = "separate",
    device: torch.device | str = "cpu",
) -> Tensor | None:
    """The mask ``(N, N)``, or ``(B, N, N)`` when ``extra_valid (B, num_extra)`` is given.

    ``N = num_denoising + num_topk + num_extra``. Returns None when nothing is masked
    (top-k queries alone).
    """
    if policy not in EXTRA_QUERY_POLICIES:
        raise ValueError(
            f"unknown extra-query policy {policy!r}; known: {', '.join(EXTRA_QUERY_POLICIES)}"
        )
    if num_denoising == 0 and num_extra == 0:
        return None
    if num_denoising and (denoising_group_size <= 0 or num_denoising % denoising_group_size):
        raise ValueError(
            f"{num_denoising} denoising queries do not split into groups of {denoising_group_size}"
        )
    n = num_denoising + num_topk + num_extra
    dn = slice(0, num_denoising)
    topk = slice(num_denoising, num_denoising + num_topk)
    extra = slice(num_denoising + num_topk, n)
    mask = torch.zeros((n, n), dtype=torch.bool, device=device)

    mask[topk, dn] = True
    if num_denoising:
        mask[dn, dn] = True
        for start in range(0, num_denoising, denoising_group_size):
            group = slice(start, start + denoising_group_size)
            mask[group, group] = False
    if num_extra:
        mask[dn, extra] = True
        mask[extra, dn] = True
        if policy in ("separate", "extra_sees_topk"):
            mask[topk, extra] = True
        if policy == "separate":
            mask[extra, topk] = True
    if extra_valid is None:
        return mask
    if tuple(extra_valid.shape[1:]) != (num_extra,):
        raise ValueError(f"extra_valid must be (B, {num_extra}), got {tuple(extra_valid.shape)}")
    b = extra_valid.shape[0]
    batched = mask.unsqueeze(0).repeat(b, 1, 1)
    hidden_columns = torch.zeros((b, n), dtype=torch.bool, device=device)
    hidden_columns[:, extra] = ~extra_valid.to(device)
    batched |= hidden_columns[:, None, :]
    diagonal = torch.arange(n, device=device)
    batched[:, diagonal, diagonal] = False
    return batched
