"""Run a convolution of this package through ``spconv.pytorch`` with the same weights.

Both use the KRSC weight layout ``(out, *kernel, in)`` (spconv 2.2+ stores every weight that
way), so parameters are shared as they are. Kernel maps made by spconv live in the same
``indice_dict`` of our :class:`SparseConvTensor`, under the same keys.
"""

from __future__ import annotations

from typing import Any

import torch

from cod_detectors.ops.sparse.backend import SparseBackendError
from cod_detectors.ops.sparse.kernel_map import KernelMap
from cod_detectors.ops.sparse.tensor import SparseConvTensor

_CLASS_NAMES = {
    ("subm", 2): "SubMConv2d",
    ("subm", 3): "SubMConv3d",
    ("regular", 2): "SparseConv2d",
    ("regular", 3): "SparseConv3d",
    ("inverse", 2): "SparseInverseConv2d",
    ("inverse", 3): "SparseInverseConv3d",
}


def make_spconv_module(
    *,
    kind: str,
    ndim: int,
    in_channels: int,
    out_channels: int,
    kernel_size: list[int],
    stride: list[int],
    padding: list[int],
    dilation: list[int],
    bias: bool,
    indice_key: str | None,
) -> torch.nn.Module:
    """The spconv module equivalent to one of ours (``kind``: subm, regular or inverse)."""
    import spconv.pytorch as spconv

    name = _CLASS_NAMES.get((kind, ndim))
    if name is None:
        raise SparseBackendError(f"spconv backend has no {kind} conv for {ndim}-D grids")
    cls = getattr(spconv, name)
    if kind == "inverse":
        return cls(in_channels, out_channels, kernel_size, indice_key=indice_key, bias=bias)
    return cls(
        in_channels,
        out_channels,
        kernel_size,
        stride=stride,
        padding=padding,
        dilation=dilation,
        bias=bias,
        indice_key=indice_key,
    )


def run_spconv(
    module: torch.nn.Module,
    *,
    weight: torch.Tensor,
    bias: torch.nn.Parameter | None,
    training: bool,
    x: SparseConvTensor,
    indice_key: str | None,
) -> SparseConvTensor:
    """Forward ``x`` through the spconv ``module`` using our ``weight`` and ``bias``."""
    import spconv.pytorch as spconv

    if indice_key is not None and isinstance(x.indice_dict.get(indice_key), KernelMap):
        raise SparseBackendError(
            f"indice_key {indice_key!r} holds a torch-backend kernel map; a network must use one"
            " sparse backend throughout"
        )
    if getattr(module, "conv1x1", False):
        # spconv 2.3's 1x1 path computes ``features @ weight.view(in, out)`` on its KRSC
        # ``(out, 1.., in)`` weight, i.e. it reads the memory as (in, out); hand it the
        # transposed matrix so that both backends compute ``features @ W(out, in).T``.
        out_channels, in_channels = weight.shape[0], weight.shape[-1]
        weight = weight.reshape(out_channels, in_channels).t().reshape(weight.shape)
    module._parameters["weight"] = weight
    module._parameters["bias"] = bias
    module.train(training)
    sp_in = spconv.SparseConvTensor(
        x.features, x.indices, list(x.spatial_shape), x.batch_size, indice_dict=x.indice_dict
    )
    sp_out: Any = module(sp_in)
    return SparseConvTensor(
        sp_out.features,
        sp_out.indices,
        [int(s) for s in sp_out.spatial_shape],
        x.batch_size,
        sp_out.indice_dict,
    )
