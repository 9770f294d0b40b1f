"""Which implementation runs a sparse convolution: pure torch or spconv.

- ``"torch"``: the kernel maps and gather/matmul/scatter of this package (CPU and CUDA,
  full autograd).
- ``"spconv"``: ``spconv.pytorch`` modules with the same arguments and weights (needs the
  ``cod-detectors[spconv]`` extra; spconv's CPU build runs forward only).
- ``"auto"`` (default): spconv when it is importable, was built with CUDA, and the features are
  on CUDA; torch otherwise (always on CPU: spconv's CPU build has no backward).

A tensor without sites (a batch whose point clouds have no point in range) runs on torch
whatever the choice: spconv 2.3's regular conv refuses it (``tensor must not empty``), ours
gives the empty output. An empty input stays empty through every later conv, so such a forward
runs on torch throughout. (A strided conv without padding can also empty a non-empty tensor;
an inverse conv of it after a spconv run then refuses the other backend's kernel map with a
:class:`SparseBackendError`. No built-in detector inverts such a conv.)

Set globally with :func:`set_backend`, or per module with the ``backend=`` argument.
"""

from __future__ import annotations

import functools
from typing import Literal

import torch

Backend = Literal["torch", "spconv", "auto"]
_VALID: tuple[str, ...] = ("torch", "spconv", "auto")
_state: dict[str, str] = {"backend": "auto"}


class SparseBackendError(ValueError):
    """Unknown backend name, or spconv requested but not importable."""


def check_backend(name: str) -> str:
    """``name`` if it is a known backend, else a clear error."""
    if name not in _VALID:
        raise SparseBackendError(f"sparse backend must be one of {list(_VALID)}, got {name!r}")
    return name


def set_backend(name: Backend) -> None:
    """Select the default sparse backend for modules built with ``backend=None``."""
    if check_backend(name) == "spconv" and not spconv_available():
        raise SparseBackendError(
            "sparse backend 'spconv' requested but spconv.pytorch is not importable"
            " (install cod-detectors[spconv])"
        )
    _state["backend"] = name


def get_backend() -> str:
    """The default sparse backend name (``"torch"``, ``"spconv"`` or ``"auto"``)."""
    return _state["backend"]


@functools.cache
def spconv_available() -> bool:
    """Whether ``spconv.pytorch`` imports."""
    try:
        import spconv.pytorch  # noqa: F401
    except Exception:
        return False
    return True


@functools.cache
def spconv_has_cuda() -> bool:
    """Whether the installed spconv was built with CUDA (the PyPI ``spconv`` wheel is CPU-only)."""
    if not spconv_available():
        return False
    try:
        from spconv.cppconstants import CPU_ONLY_BUILD
    except Exception:
        return False
    return not CPU_ONLY_BUILD


def resolve_backend(name: str | None, features: torch.Tensor) -> str:
    """The backend that runs now: ``"torch"`` or ``"spconv"``."""
    chosen = check_backend(name) if name is not None else get_backend()
    if chosen == "spconv" and not spconv_available():
        raise SparseBackendError(
            "sparse backend 'spconv' requested but spconv.pytorch is not importable"
        )
    if features.shape[0] == 0:  # see the module docstring
        return "torch"
    if chosen == "auto":
        return "spconv" if features.is_cuda and spconv_has_cuda() else "torch"
    return chosen
