"""The sparse tensor: active sites of a regular grid with a feature row each.

Mirrors ``spconv.pytorch.SparseConvTensor`` (spconv 2.x) so that code written for one runs on
the other:

- ``features``: ``(N, C)`` float, one row per active site.
- ``indices``: ``(N, 1 + D)`` int32, ``[batch, z, y, x]`` for 3D (``D = 3``) or
  ``[batch, y, x]`` for 2D; sites are unique within the tensor.
- ``spatial_shape``: ``D`` ints, the grid size (``[Z, Y, X]`` or ``[Y, X]``).
- ``batch_size``: number of samples; ``indices[:, 0]`` lies in ``[0, batch_size)``.
- ``indice_dict``: kernel maps cached by ``indice_key``; submanifold convolutions sharing a key
  reuse one map and an inverse convolution inverts the regular convolution of its key.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch


class SparseTensorError(ValueError):
    """A sparse tensor or sparse convolution was given inconsistent input."""


class SparseConvTensor:
    """Sparse ``D``-dimensional feature map; see the module docstring for the fields.

    Positional arguments follow spconv: ``SparseConvTensor(features, indices, spatial_shape,
    batch_size)``.
    """

    def __init__(
        self,
        features: torch.Tensor,
        indices: torch.Tensor,
        spatial_shape: Sequence[int],
        batch_size: int,
        indice_dict: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(features, torch.Tensor) or features.dim() != 2:
            shape = tuple(features.shape) if isinstance(features, torch.Tensor) else type(features)
            raise SparseTensorError(f"SparseConvTensor: features must be (N, C), got {shape}")
        spatial_shape = [int(s) for s in spatial_shape]
        ndim = len(spatial_shape)
        if ndim not in (1, 2, 3, 4):
            raise SparseTensorError(
                f"SparseConvTensor: spatial_shape must have 1 to 4 entries, got {spatial_shape}"
            )
        if (
            not isinstance(indices, torch.Tensor)
            or indices.dim() != 2
            or indices.shape[1] != 1 + ndim
        ):
            shape = tuple(indices.shape) if isinstance(indices, torch.Tensor) else type(indices)
            raise SparseTensorError(
                f"SparseConvTensor: indices must be (N, {1 + ndim}) for a {ndim}-D spatial_shape,"
                f" got {shape}"
            )
        if indices.dtype.is_floating_point or indices.dtype == torch.bool:
            raise SparseTensorError(
                f"SparseConvTensor: indices must be an integer tensor, got {indices.dtype}"
            )
        if indices.shape[0] != features.shape[0]:
            raise SparseTensorError(
                f"SparseConvTensor: {features.shape[0]} feature rows but {indices.shape[0]} indices"
            )
        if indices.dtype != torch.int32:
            indices = indices.to(torch.int32)
        self.features = features
        self.indices = indices
        self.spatial_shape = spatial_shape
        self.batch_size = int(batch_size)
        self.indice_dict: dict[str, Any] = {} if indice_dict is None else indice_dict

    @property
    def ndim(self) -> int:
        """Number of spatial dimensions ``D``."""
        return len(self.spatial_shape)

    @property
    def spatial_size(self) -> int:
        """Number of grid cells per sample, ``prod(spatial_shape)``."""
        size = 1
        for s in self.spatial_shape:
            size *= s
        return size

    def replace_feature(self, features: torch.Tensor) -> SparseConvTensor:
        """Same sites and cached kernel maps, new ``(N, C')`` features."""
        if features.dim() != 2 or features.shape[0] != self.features.shape[0]:
            raise SparseTensorError(
                f"replace_feature: expected ({self.features.shape[0]}, C) features,"
                f" got {tuple(features.shape)}"
            )
        return SparseConvTensor(
            features, self.indices, self.spatial_shape, self.batch_size, self.indice_dict
        )

    def find_indice_pair(self, key: str | None) -> Any:
        """The kernel map cached under ``key``, or None."""
        if key is None:
            return None
        return self.indice_dict.get(key)

    def dense(self, channels_first: bool = True) -> torch.Tensor:
        """Dense map ``(B, C, *spatial_shape)`` (or ``(B, *spatial_shape, C)``), zeros elsewhere."""
        channels = self.features.shape[1]
        out = self.features.new_zeros((self.batch_size, *self.spatial_shape, channels))
        # also with no sites: the map stays in the features' autograd graph
        out = out.index_put((*self.indices.long().unbind(1),), self.features)
        if channels_first:
            perm = (0, self.ndim + 1, *range(1, self.ndim + 1))
            out = out.permute(*perm).contiguous()
        return out

    def __repr__(self) -> str:
        return (
            f"SparseConvTensor(n={self.features.shape[0]}, channels={self.features.shape[1]},"
            f" spatial_shape={self.spatial_shape}, batch_size={self.batch_size},"
            f" keys={sorted(self.indice_dict)})"
        )
