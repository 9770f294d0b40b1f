"""Sparse convolution on a kernel map: per kernel offset gather → matmul → scatter-add.

Weights are in spconv 2.x's KRSC layout, ``(out_channels, *kernel_size, in_channels)``: the
weight of kernel offset ``k`` (row-major over the kernel) maps input channels to output
channels as ``weight[:, k..., :]`` ``(out, in)``. Everything here is differentiable by
torch autograd (``index_select``, ``mm`` and ``index_add``).
"""

from __future__ import annotations

import torch

from cod_detectors.ops.sparse.kernel_map import KernelMap


def offset_matrices(weight: torch.Tensor) -> torch.Tensor:
    """KRSC ``(out, *kernel, in)`` weight → ``(K, in, out)`` matrices, one per kernel offset."""
    out_channels, in_channels = weight.shape[0], weight.shape[-1]
    return weight.reshape(out_channels, -1, in_channels).permute(1, 2, 0)


def conv_features(
    features: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor | None,
    kernel_map: KernelMap,
    *,
    inverse: bool = False,
) -> torch.Tensor:
    """Output features of one sparse convolution.

    Args:
        features: ``(N_in, C_in)`` input features (rows of ``kernel_map.indices``, or of
            ``kernel_map.out_indices`` when ``inverse``).
        weight: ``(C_out, *kernel_size, C_in)`` KRSC weight.
        bias: ``(C_out,)`` or None.
        kernel_map: the pairs of a submanifold or regular convolution.
        inverse: run the map backwards (the inverse conv of a regular conv): inputs are the
            regular conv's outputs and outputs its inputs, pairs keep their offset.

    Returns:
        ``(N_out, C_out)`` features, rows of ``kernel_map.out_indices`` (``.indices`` when
        ``inverse``).
    """
    mats = offset_matrices(weight)
    num_out = kernel_map.num_in if inverse else kernel_map.num_out
    out_channels = weight.shape[0]
    if kernel_map.identity_offset is not None and not inverse:
        out = torch.mm(features, mats[kernel_map.identity_offset])
    else:
        out = features.new_zeros((num_out, out_channels))
    for k, in_rows, out_rows in kernel_map.pairs:
        if inverse:
            in_rows, out_rows = out_rows, in_rows
        block = torch.mm(features.index_select(0, in_rows), mats[k])
        out.index_add_(0, out_rows, block)
    if bias is not None:
        out = out + bias
    return out
