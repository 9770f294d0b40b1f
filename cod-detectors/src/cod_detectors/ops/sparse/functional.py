"""Sparse convolution on a kernel map: per kernel offset gather → matmul → scatter-add.

Weights are in spconv 2.x's KRSC layout, ``(out_channels, *kernel_size, in_channels)``: the
weight of kernel offset ``k`` (row-major over the kernel) maps input channels to output
channels as ``weight[:, k..., :]`` ``(out, in)``.

The convolution is a ``torch.autograd.Function`` with a hand-written backward (the same
gather → matmul → scatter-add with the roles of the rows swapped), so that backward keeps one
gradient buffer per tensor instead of one per kernel offset. It is differentiable once
(no double backward), which is what training needs.

Under ``torch.autocast`` the convolution runs in the autocast dtype (bfloat16 / float16): the
matmuls take and give that dtype, the scatter-add sums and the weight gradient are accumulated
in float32, and the output has the autocast dtype, as an autocast ``mm`` would; gradients come
back in the dtypes of the features and the weight. Outside autocast it runs in the features'
dtype exactly as before.
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from cod_detectors.ops.sparse.kernel_map import KernelMap


def offset_matrices(weight: torch.Tensor) -> torch.Tensor:
    """KRSC ``(out, *kernel, in)`` weight → ``(K, in, out)`` matrices, one per kernel offset."""
    out_channels, in_channels = weight.shape[0], weight.shape[-1]
    return weight.reshape(out_channels, -1, in_channels).permute(1, 2, 0)


def _pairs(kernel_map: KernelMap, inverse: bool):
    for k, in_rows, out_rows in kernel_map.pairs:
        yield (k, out_rows, in_rows) if inverse else (k, in_rows, out_rows)


def _identity(kernel_map: KernelMap, inverse: bool) -> int | None:
    return None if inverse else kernel_map.identity_offset


#: dtypes whose sums are accumulated in float32
_LOW_PRECISION = (torch.float16, torch.bfloat16)


def _accumulator(dtype: torch.dtype) -> torch.dtype:
    return torch.float32 if dtype in _LOW_PRECISION else dtype


class _SparseConvFunction(torch.autograd.Function):
    """Gather → matmul → scatter-add in ``compute`` dtype, sums in float32 for 16-bit dtypes.

    Autocast is switched off inside: the inputs are cast explicitly, so forward and backward
    see the same dtypes whether or not the caller runs under ``torch.autocast``.
    """

    @staticmethod
    def forward(ctx, features, weight, kernel_map: KernelMap, inverse: bool, compute):
        with torch.autocast(features.device.type, enabled=False):
            acc = _accumulator(compute)
            x = features.to(compute)
            mats = offset_matrices(weight).to(compute)
            num_out = kernel_map.num_in if inverse else kernel_map.num_out
            centre = _identity(kernel_map, inverse)
            if centre is not None:
                out = torch.mm(x, mats[centre]).to(acc)
            else:
                out = features.new_zeros((num_out, weight.shape[0]), dtype=acc)
            for k, in_rows, out_rows in _pairs(kernel_map, inverse):
                out.index_add_(0, out_rows, torch.mm(x.index_select(0, in_rows), mats[k]).to(acc))
        ctx.save_for_backward(features, weight)
        ctx.kernel_map = kernel_map
        ctx.inverse = inverse
        ctx.compute = compute
        return out.to(compute)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out):
        features, weight = ctx.saved_tensors
        kernel_map, inverse, compute = ctx.kernel_map, ctx.inverse, ctx.compute
        need_features, need_weight = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        acc = _accumulator(compute)
        with torch.autocast(grad_out.device.type, enabled=False):
            grad_out = grad_out.contiguous().to(compute)
            x = features.to(compute)
            mats = offset_matrices(weight).to(compute)
            grad_mats = (
                torch.zeros(mats.shape, dtype=acc, device=mats.device) if need_weight else None
            )
            grad_features = None
            centre = _identity(kernel_map, inverse)
            if need_features:
                if centre is not None:
                    grad_features = torch.mm(grad_out, mats[centre].t()).to(acc)
                else:
                    grad_features = torch.zeros(features.shape, dtype=acc, device=features.device)
            if need_weight and centre is not None:
                grad_mats[centre] = torch.mm(x.t(), grad_out)
            for k, in_rows, out_rows in _pairs(kernel_map, inverse):
                g = grad_out.index_select(0, out_rows)
                if need_features:
                    grad_features.index_add_(0, in_rows, torch.mm(g, mats[k].t()).to(acc))
                if need_weight:
                    grad_mats[k] = torch.mm(x.index_select(0, in_rows).t(), g)
        grad_weight = None
        if need_weight:
            grad_weight = grad_mats.permute(2, 0, 1).reshape(weight.shape).to(weight.dtype)
        if grad_features is not None:
            grad_features = grad_features.to(features.dtype)
        return grad_features, grad_weight, None, None, None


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
        ``inverse``), in the autocast dtype when autocast is on, else the features' dtype.
    """
    device_type = features.device.type
    if torch.is_autocast_enabled(device_type):
        compute = torch.get_autocast_dtype(device_type)
    else:
        compute = features.dtype
    out = _SparseConvFunction.apply(features.contiguous(), weight, kernel_map, inverse, compute)
    if bias is not None:
        out = out + bias.to(out.dtype)
    return out
