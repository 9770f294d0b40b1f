"""Write a geometry function once for numpy arrays and torch tensors.

torch accepts numpy's spelling (``axis=``, ``concatenate``, ``amax``, ``clip``, ``einsum``) for the
operations used here, so a function picks its namespace from its input and the same code runs on
both; :func:`matrix_like` brings a numpy calibration matrix to the input's type, dtype and device.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

Array = np.ndarray | torch.Tensor


def namespace(x: Array) -> Any:
    """``torch`` for a tensor, ``numpy`` otherwise."""
    return torch if isinstance(x, torch.Tensor) else np


def matrix_like(matrix: np.ndarray, like: Array) -> Array:
    """``matrix`` as the same kind of array as ``like`` (dtype and device for tensors)."""
    if isinstance(like, torch.Tensor):
        return torch.tensor(np.array(matrix), dtype=like.dtype, device=like.device)
    return np.asarray(
        matrix, dtype=like.dtype if np.issubdtype(like.dtype, np.floating) else np.float64
    )


def to_float(x: Array) -> Array:
    """Floating-point view of ``x``: float64 for integer numpy input, unchanged otherwise."""
    if isinstance(x, torch.Tensor):
        return x if x.is_floating_point() else x.double()
    x = np.asarray(x)
    return x if np.issubdtype(x.dtype, np.floating) else x.astype(np.float64)
