"""Simulated CUDA placement on the CPU, for tests: no GPU here, and CI has none.

Tensors "on CUDA" are CPU tensors recorded in a registry. Inside :class:`SimulatedCuda` (a
``TorchFunctionMode``) they report ``device == cuda:0``; ``.to("cuda")``, ``.cuda()`` and
factories given ``device="cuda"`` make such tensors, ``.cpu()`` makes plain ones, and results
of an op on them are recorded too. Every op that a real GPU would refuse is reported
(:attr:`SimulatedCuda.reports`): one mixing a CUDA tensor with a CPU tensor of dimension > 0
(0-dim CPU tensors are allowed as scalars, as on a GPU), a CPU tensor indexed by a CUDA index,
a CPU value written into a CUDA tensor, and ``.numpy()`` of a CUDA tensor.

It checks placement only: not CUDA kernels, autocast op lists or dtypes. Autograd's backward
is not traced (it runs outside the mode).
"""

from __future__ import annotations

import traceback
import weakref
from typing import Any

import torch
from torch import nn
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_flatten, tree_map

CUDA = torch.device("cuda", 0)
_DEVICE_GETTER = torch._C.TensorBase.__dict__["device"]
_IS_CUDA_GETTER = torch._C.TensorBase.__dict__["is_cuda"]


def _wants_cuda(device: Any) -> bool | None:
    """True/False for a device argument naming CUDA or not; None when it names no device."""
    if isinstance(device, torch.device):
        return device.type == "cuda"
    if isinstance(device, str):
        try:
            return torch.device(device).type == "cuda"
        except RuntimeError:
            return None
    return None


class SimulatedCuda(TorchFunctionMode):
    """``with SimulatedCuda() as sim: ...``; then ``sim.reports`` lists ``(problem, op, where)``
    (``where``: the innermost frames of this repository's code)."""

    def __init__(self) -> None:
        super().__init__()
        self._on_cuda: weakref.WeakValueDictionary[int, torch.Tensor] = (
            weakref.WeakValueDictionary()
        )
        self.reports: list[tuple[str, str, str]] = []

    # ------------------------------------------------------------------ placement
    def on_cuda(self, tensor: Any) -> bool:
        return isinstance(tensor, torch.Tensor) and self._on_cuda.get(id(tensor)) is tensor

    def _mark(self, tensor: Any) -> Any:
        if isinstance(tensor, torch.Tensor):
            self._on_cuda[id(tensor)] = tensor
        return tensor

    def move_module(self, module: nn.Module) -> nn.Module:
        """``module.to("cuda")`` for the simulation: its parameters and buffers are marked."""
        for tensor in [*module.parameters(), *module.buffers()]:
            self._mark(tensor)
        return module

    def _report(self, problem: str, func: Any) -> None:
        frames = [f for f in traceback.extract_stack() if "/src/cod_" in f.filename]
        where = " <- ".join(
            f"{f.filename.rsplit('/src/', 1)[-1]}:{f.lineno}" for f in reversed(frames[-3:])
        )
        self.reports.append((problem, getattr(func, "__name__", str(func)), where))

    # ------------------------------------------------------------------ the mode
    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = dict(kwargs or {})
        owner = getattr(func, "__self__", None)
        if owner is _DEVICE_GETTER:
            return CUDA if self.on_cuda(args[0]) else torch.device("cpu")
        if owner is _IS_CUDA_GETTER:
            return self.on_cuda(args[0])
        if func is torch.Tensor.numpy:
            if self.on_cuda(args[0]):
                self._report("numpy() of a CUDA tensor", func)
            return func(*args, **kwargs)
        if func is torch.Tensor.cpu:
            out = func(*args, **kwargs)
            return out.view_as(out) if self.on_cuda(out) else out
        if func is torch.Tensor.cuda:
            return self._mark(args[0].view_as(args[0]))
        wants = _wants_cuda(kwargs.get("device"))
        if "device" in kwargs and wants:
            kwargs["device"] = "cpu"
        if func is torch.Tensor.to:
            return self._to(func, args, kwargs, wants)
        flat, _ = tree_flatten((args, kwargs))
        tensors = [x for x in flat if isinstance(x, torch.Tensor)]
        if func in (torch.Tensor.__getitem__, torch.Tensor.__setitem__):
            self._check_indexing(func, args)
        elif any(self.on_cuda(t) for t in tensors) and any(
            not self.on_cuda(t) and t.dim() > 0 for t in tensors
        ):
            self._report("CUDA and CPU tensors in one op", func)
        out = func(*args, **kwargs)
        base_on_cuda = func is torch.Tensor.__getitem__ and self.on_cuda(args[0])
        if (
            wants
            or base_on_cuda
            or (func is not torch.Tensor.__getitem__ and any(self.on_cuda(t) for t in tensors))
        ):
            tree_map(self._mark, out)
        return out

    def _to(self, func, args, kwargs, wants):
        plain_args = [args[0]]
        for arg in args[1:]:
            target = _wants_cuda(arg)
            if target is not None:
                wants = target
                plain_args.append(torch.device("cpu"))
                continue
            if isinstance(arg, torch.Tensor):
                wants = self.on_cuda(arg)
            plain_args.append(arg)
        out = func(*plain_args, **kwargs)
        if wants is None:
            wants = self.on_cuda(args[0])
        if out is args[0] and wants != self.on_cuda(out):
            out = out.view_as(out)  # a moved tensor is a new one
        return self._mark(out) if wants else out

    def _check_indexing(self, func, args) -> None:
        base = args[0]
        index_tensors = [i for i in tree_flatten(args[1])[0] if isinstance(i, torch.Tensor)]
        if not self.on_cuda(base) and any(self.on_cuda(i) for i in index_tensors):
            self._report("a CPU tensor indexed by a CUDA tensor", func)
        if func is torch.Tensor.__setitem__:
            value = args[2]
            if isinstance(value, torch.Tensor):
                if self.on_cuda(base) and not self.on_cuda(value) and value.dim() > 0:
                    self._report("a CPU value written into a CUDA tensor", func)
                if not self.on_cuda(base) and self.on_cuda(value):
                    self._report("a CUDA value written into a CPU tensor", func)
