"""torch.distributed for the engine: the process group torchrun describes (gloo on CPU, NCCL on
CUDA), rank-0 helpers and object gathering for sharded evaluation."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.distributed as dist

from cod_core.errors import CodInputError

__all__ = [
    "DistContext",
    "any_rank",
    "gather_to_rank0",
    "mean_over_ranks",
    "setup_distributed",
    "unused_parameter_search",
]


@dataclass(frozen=True, kw_only=True)
class DistContext:
    """Where this process stands: ``rank`` of ``world`` processes, its ``device``."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def distributed(self) -> bool:
        return self.world > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    def broadcast(self, value: Any) -> Any:
        """Rank 0's ``value`` on every rank."""
        if not self.distributed:
            return value
        box = [value]
        dist.broadcast_object_list(box, src=0)
        return box[0]


def _device(preference: str, local_rank: int) -> torch.device:
    if preference == "cuda" or (preference == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise CodInputError(f"device 'cuda' asked for, but this torch ({torch.__version__}) "
                                "sees no CUDA GPU; use auto or cpu")  # fmt: skip
        torch.cuda.set_device(local_rank)
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def inference_device(preference: str = "auto") -> torch.device:
    """The device one process predicts on, for ``runtime.device`` (``auto``: the first CUDA
    GPU when there is one, else the CPU)."""
    return _device(preference, local_rank=0)


def setup_distributed(device: str = "auto") -> DistContext:
    """The context of this process; joins the process group when torchrun started it
    (``WORLD_SIZE`` > 1), with NCCL on CUDA and gloo on the CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    torch_device = _device(device, local_rank)
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if torch_device.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend)

    return DistContext(rank=rank, world=world, local_rank=local_rank, device=torch_device)


def gather_to_rank0(context: DistContext, items: list[Any]) -> list[Any] | None:
    """Every rank's ``items`` concatenated on rank 0 (rank order); None on the other ranks."""
    if not context.distributed:
        return list(items)
    gathered: list[list[Any]] | None = [None] * context.world if context.is_main else None
    dist.gather_object(items, gathered, dst=0)
    if not context.is_main:
        return None
    return [item for part in gathered for item in part]


def mean_over_ranks(context: DistContext, values: dict[str, float]) -> dict[str, float]:
    """The mean of each value over the ranks (the loss of the global batch)."""
    if not context.distributed:
        return values
    keys = sorted(values)
    tensor = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=context.device)
    dist.all_reduce(tensor)
    tensor /= context.world
    return {k: float(v) for k, v in zip(keys, tensor.tolist())}


def any_rank(context: DistContext, flag: bool) -> bool:
    """Whether ``flag`` is set on any rank (so that all ranks stop together)."""
    if not context.distributed:
        return flag
    value = torch.tensor([1.0 if flag else 0.0], device=context.device)
    dist.all_reduce(value)
    return bool(value.item() > 0)


def unused_parameter_search(setting: str, model: torch.nn.Module) -> bool:
    """DDP's ``find_unused_parameters`` for ``runtime.find_unused_parameters``: ``"on"``,
    ``"off"``, or ``"auto"``: off for a built-in 3D detector trained alone (``cod_detectors``;
    every parameter gets a gradient in every step, a batch without points included, which
    their conformance test checks), on for everything else (the fusion leaves some parameters
    without gradient in a step; a plugin detector may skip a layer on a batch without points,
    and without the search the ranks would pair unlike collectives)."""
    if setting not in ("auto", "on", "off"):
        from cod_core.engine.config import ConfigError

        raise ConfigError(
            f"runtime.find_unused_parameters must be auto, on or off, got {setting!r}"
        )
    if setting != "auto":
        return setting == "on"
    return not type(model).__module__.startswith("cod_detectors.")
