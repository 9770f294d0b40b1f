"""Sparse convolution with spconv 2.x's API: pure-torch backend, spconv backend on CUDA.

Sites are ``indices (N, 1 + D)`` int32 ``[batch, z, y, x]`` (3D) or ``[batch, y, x]`` (2D)
with ``features (N, C)``; weights are KRSC ``(out, *kernel, in)`` like spconv 2.x. See
:mod:`.modules` for the convolution semantics and :mod:`.backend` for backend selection.
"""

from cod_detectors.ops.sparse.backend import (
    SparseBackendError,
    get_backend,
    resolve_backend,
    set_backend,
    spconv_available,
    spconv_has_cuda,
)
from cod_detectors.ops.sparse.functional import conv_features
from cod_detectors.ops.sparse.kernel_map import (
    KernelMap,
    build_regular_map,
    build_subm_map,
    conv_output_shape,
)
from cod_detectors.ops.sparse.modules import (
    SparseConv2d,
    SparseConv3d,
    SparseInverseConv2d,
    SparseInverseConv3d,
    SparseModule,
    SparseSequential,
    SubMConv2d,
    SubMConv3d,
    ToDense,
)
from cod_detectors.ops.sparse.tensor import SparseConvTensor, SparseTensorError
from cod_detectors.ops.sparse.weights import weight_from_spconv, weight_to_spconv

__all__ = [
    "KernelMap",
    "SparseBackendError",
    "SparseConv2d",
    "SparseConv3d",
    "SparseConvTensor",
    "SparseInverseConv2d",
    "SparseInverseConv3d",
    "SparseModule",
    "SparseSequential",
    "SparseTensorError",
    "SubMConv2d",
    "SubMConv3d",
    "ToDense",
    "build_regular_map",
    "build_subm_map",
    "conv_features",
    "conv_output_shape",
    "get_backend",
    "resolve_backend",
    "set_backend",
    "spconv_available",
    "spconv_has_cuda",
    "weight_from_spconv",
    "weight_to_spconv",
]
