"""Sparse convolution modules with spconv 2.x names, arguments and weight layout.

Every conv holds ``weight (out_channels, *kernel_size, in_channels)`` (spconv's KRSC) and
``bias (out_channels,)`` or None, so state dicts load between this package and spconv as they
are. Input and output are :class:`SparseConvTensor`; ``indices`` are ``[batch, z, y, x]`` (3D)
or ``[batch, y, x]`` (2D).

- ``SubMConv2d/3d``: output sites = input sites (odd kernels; ``padding`` and ``stride`` are
  accepted for spconv compatibility and ignored, as in spconv).
- ``SparseConv2d/3d``: output site ``o`` is active when ``o * stride - padding + k * dilation``
  is an input site for some kernel offset ``k``; spatial shape
  ``(S + 2p - d (k - 1) - 1) // stride + 1``. With an ``indice_key`` its map is cached so that
  ``SparseInverseConv`` of the same key restores the input sites.
- ``SparseInverseConv2d/3d``: the transpose of the regular conv cached under ``indice_key``:
  output sites and spatial shape are that conv's input ones.
- ``SparseSequential``: sparse modules get the tensor, other modules (BatchNorm1d, ReLU …)
  get ``.features``.
- ``ToDense``: ``(B, C, *spatial_shape)`` dense tensor.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import torch
from torch import nn

from cod_detectors.ops.batch_norm import batch_norm_rows
from cod_detectors.ops.sparse.backend import SparseBackendError, check_backend, resolve_backend
from cod_detectors.ops.sparse.functional import conv_features
from cod_detectors.ops.sparse.kernel_map import KernelMap, build_regular_map, build_subm_map
from cod_detectors.ops.sparse.tensor import SparseConvTensor, SparseTensorError

IntOrSeq = int | Sequence[int]


def _expand(value: IntOrSeq, ndim: int, name: str) -> list[int]:
    if isinstance(value, int):
        return [value] * ndim
    values = [int(v) for v in value]
    if len(values) != ndim:
        raise SparseTensorError(f"sparse conv: {name} needs {ndim} values, got {values}")
    return values


class SparseModule(nn.Module):
    """Marker base class: :class:`SparseSequential` passes these the whole sparse tensor."""


class _SparseConvNd(SparseModule):
    kind: str = "regular"
    ndim: int = 3

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: IntOrSeq = 3,
        stride: IntOrSeq = 1,
        padding: IntOrSeq = 0,
        dilation: IntOrSeq = 1,
        groups: int = 1,
        bias: bool = True,
        indice_key: str | None = None,
        *,
        backend: str | None = None,
    ) -> None:
        super().__init__()
        if groups != 1:
            raise SparseTensorError("sparse conv: groups != 1 is not supported (as in spconv)")
        self.in_channels = int(in_channels)
        self.out_channels = int(out_channels)
        self.kernel_size = _expand(kernel_size, self.ndim, "kernel_size")
        self.stride = _expand(stride, self.ndim, "stride")
        self.padding = _expand(padding, self.ndim, "padding")
        self.dilation = _expand(dilation, self.ndim, "dilation")
        self.indice_key = indice_key
        self.backend = None if backend is None else check_backend(backend)
        if self.kind == "subm" and any(k % 2 == 0 for k in self.kernel_size):
            raise SparseTensorError(
                f"submanifold conv needs odd kernel sizes, got {self.kernel_size}"
            )
        if self.kind == "inverse" and indice_key is None:
            raise SparseTensorError("SparseInverseConv needs the indice_key of the conv it inverts")
        self.weight = nn.Parameter(torch.empty(self.out_channels, *self.kernel_size, in_channels))
        self.bias = nn.Parameter(torch.empty(self.out_channels)) if bias else None
        self._spconv_module: nn.Module | None = None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Kaiming-uniform init with fan-in ``in_channels * prod(kernel_size)`` (as spconv)."""
        fan_in = self.in_channels * math.prod(self.kernel_size)
        bound = 1.0 / math.sqrt(fan_in)
        with torch.no_grad():
            # kaiming_uniform_(a=sqrt(5)) gives bound sqrt(6 / ((1 + 5) * fan_in)) = 1/sqrt(fan_in)
            self.weight.uniform_(-bound, bound)
            if self.bias is not None:
                self.bias.uniform_(-bound, bound)

    def extra_repr(self) -> str:
        text = (
            f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size},"
            f" stride={self.stride}, padding={self.padding}, dilation={self.dilation},"
            f" bias={self.bias is not None}, indice_key={self.indice_key!r}"
        )
        return text if self.backend is None else f"{text}, backend={self.backend!r}"

    def forward(self, x: SparseConvTensor) -> SparseConvTensor:
        if not isinstance(x, SparseConvTensor):
            raise SparseTensorError(
                f"{type(self).__name__}: expected a SparseConvTensor, got {type(x).__name__}"
            )
        if x.ndim != self.ndim:
            raise SparseTensorError(
                f"{type(self).__name__}: expected a {self.ndim}-D sparse tensor, got {x.ndim}-D"
            )
        if x.features.shape[1] != self.in_channels:
            raise SparseTensorError(
                f"{type(self).__name__}: expected {self.in_channels} input channels,"
                f" got {x.features.shape[1]}"
            )
        if resolve_backend(self.backend, x.features) == "spconv":
            return self._forward_spconv(x)
        return self._forward_torch(x)

    def _forward_spconv(self, x: SparseConvTensor) -> SparseConvTensor:
        from cod_detectors.ops.sparse.spconv_backend import make_spconv_module, run_spconv

        if self._spconv_module is None:
            module = make_spconv_module(
                kind=self.kind,
                ndim=self.ndim,
                in_channels=self.in_channels,
                out_channels=self.out_channels,
                kernel_size=self.kernel_size,
                stride=self.stride,
                padding=self.padding,
                dilation=self.dilation,
                bias=self.bias is not None,
                indice_key=self.indice_key,
            )
            # Kept out of the module tree so that state_dict and .to() see one weight.
            object.__setattr__(self, "_spconv_module", module)
        return run_spconv(
            self._spconv_module,
            weight=self.weight,
            bias=self.bias,
            training=self.training,
            x=x,
            indice_key=self.indice_key,
        )

    def _cached_map(self, x: SparseConvTensor) -> KernelMap | None:
        entry = x.find_indice_pair(self.indice_key)
        if entry is None:
            return None
        if not isinstance(entry, KernelMap):
            raise SparseBackendError(
                f"indice_key {self.indice_key!r} holds a spconv kernel map; a network must use"
                " one sparse backend throughout"
            )
        return entry

    def _forward_torch(self, x: SparseConvTensor) -> SparseConvTensor:
        entry = self._cached_map(x)
        if self.kind == "inverse":
            if entry is None or entry.is_subm:
                raise SparseTensorError(
                    f"{type(self).__name__}: no regular conv cached under indice_key"
                    f" {self.indice_key!r} to invert"
                )
            if entry.num_out != x.features.shape[0] or entry.out_spatial_shape != x.spatial_shape:
                raise SparseTensorError(
                    f"{type(self).__name__}: input does not match the output of the conv cached"
                    f" under {self.indice_key!r}"
                )
            if entry.ksize != self.kernel_size:
                raise SparseTensorError(
                    f"{type(self).__name__}: kernel_size {self.kernel_size} differs from the"
                    f" inverted conv's {entry.ksize}"
                )
            features = conv_features(x.features, self.weight, self.bias, entry, inverse=True)
            return SparseConvTensor(
                features, entry.indices, entry.spatial_shape, x.batch_size, dict(x.indice_dict)
            )
        if entry is not None:
            self._check_reuse(entry, x)
            kernel_map = entry
        elif self.kind == "subm":
            kernel_map = build_subm_map(x.indices, x.spatial_shape, self.kernel_size, self.dilation)
        else:
            kernel_map = build_regular_map(
                x.indices,
                x.spatial_shape,
                self.kernel_size,
                self.stride,
                self.padding,
                self.dilation,
            )
        indice_dict = dict(x.indice_dict)
        if self.indice_key is not None and entry is None:
            indice_dict[self.indice_key] = kernel_map
        features = conv_features(x.features, self.weight, self.bias, kernel_map)
        return SparseConvTensor(
            features,
            kernel_map.out_indices,
            kernel_map.out_spatial_shape,
            x.batch_size,
            indice_dict,
        )

    def _check_reuse(self, entry: KernelMap, x: SparseConvTensor) -> None:
        name = type(self).__name__
        if self.kind != "subm" or not entry.is_subm:
            raise SparseTensorError(
                f"{name}: indice_key {self.indice_key!r} already used; only submanifold convs"
                " may share a key"
            )
        if (
            entry.num_in != x.features.shape[0]
            or entry.spatial_shape != x.spatial_shape
            or entry.ksize != self.kernel_size
            or entry.dilation != self.dilation
        ):
            raise SparseTensorError(
                f"{name}: indice_key {self.indice_key!r} was built for other sites, kernel or"
                " dilation"
            )


class SubMConv2d(_SparseConvNd):
    """Submanifold 2D conv on ``[batch, y, x]`` sites; weight ``(out, kH, kW, in)``."""

    kind = "subm"
    ndim = 2


class SubMConv3d(_SparseConvNd):
    """Submanifold 3D conv on ``[batch, z, y, x]`` sites; weight ``(out, kD, kH, kW, in)``."""

    kind = "subm"
    ndim = 3


class SparseConv2d(_SparseConvNd):
    """Regular 2D sparse conv (spconv semantics); weight ``(out, kH, kW, in)``."""

    kind = "regular"
    ndim = 2


class SparseConv3d(_SparseConvNd):
    """Regular 3D sparse conv (spconv semantics); weight ``(out, kD, kH, kW, in)``."""

    kind = "regular"
    ndim = 3


class _SparseInverseConvNd(_SparseConvNd):
    kind = "inverse"

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: IntOrSeq,
        indice_key: str | None = None,
        bias: bool = True,
        *,
        backend: str | None = None,
    ) -> None:
        super().__init__(
            in_channels,
            out_channels,
            kernel_size,
            bias=bias,
            indice_key=indice_key,
            backend=backend,
        )


class SparseInverseConv2d(_SparseInverseConvNd):
    """Inverse of the regular 2D conv cached under ``indice_key``; weight ``(out, kH, kW, in)``."""

    ndim = 2


class SparseInverseConv3d(_SparseInverseConvNd):
    """Inverse of the regular 3D conv under ``indice_key``; weight ``(out, kD, kH, kW, in)``."""

    ndim = 3


class SparseSequential(SparseModule, nn.Sequential):
    """``nn.Sequential`` over a :class:`SparseConvTensor`.

    Sparse modules (ours, or spconv's) receive the tensor; any other module receives the
    ``(N, C)`` features, also when there are no sites (spconv's ``SparseSequential`` skips
    them then; we do not, see :mod:`cod_detectors.ops.batch_norm`).
    """

    def forward(self, x: SparseConvTensor) -> SparseConvTensor:  # type: ignore[override]
        for module in self:
            if isinstance(module, SparseModule) or _is_spconv_module(module):
                x = module(x)
            elif isinstance(x, SparseConvTensor):
                norm = isinstance(module, nn.modules.batchnorm._BatchNorm)
                rows = batch_norm_rows(module, x.features) if norm else module(x.features)
                x = x.replace_feature(rows)
            else:
                x = module(x)
        return x


class ToDense(SparseModule):
    """Sparse tensor → dense ``(B, C, *spatial_shape)``."""

    def forward(self, x: SparseConvTensor) -> torch.Tensor:
        return x.dense()


def _is_spconv_module(module: nn.Module) -> bool:
    """Whether ``module`` is one of spconv's sparse modules (without importing spconv)."""
    spconv_modules = sys.modules.get("spconv.pytorch.modules")
    return spconv_modules is not None and isinstance(module, spconv_modules.SparseModule)
