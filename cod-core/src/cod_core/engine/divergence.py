"""A training whose loss is no longer a finite number stops, in one line, before the optimizer
step that would write NaN into the weights (detectron2's trainer checks the same).

Without it a diverged run goes on to its last step, saves NaN weights and is scored as a model
that finds nothing: a silently wrong number.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import nn

from cod_core.errors import NonFiniteOutputError, TrainingDivergedError

__all__ = [
    "DivergenceGuard",
    "TrainingDivergedError",
    "check_finite_loss",
    "check_finite_weights",
    "divergence_error",
    "non_finite_tensors",
]


def _advice(checkpoints: Path) -> str:
    return (
        f"The training stopped without saving; {checkpoints / 'last.pt'} is from before, if "
        "any. The same seeded run diverges at the same step again: lower optimization.lr (cod "
        "train --set optimization.lr=...), or look for broken training frames"
    )


def non_finite_tensors(weights: Mapping[str, torch.Tensor]) -> list[str]:
    """The names of the floating-point tensors of ``weights`` that hold NaN or infinity."""
    return [name for name, value in weights.items()
            if torch.is_tensor(value) and value.is_floating_point()
            and not bool(torch.isfinite(value).all())]  # fmt: skip


def check_finite_weights(model: nn.Module, *, step: int, epoch: int, checkpoints: Path) -> None:
    """Raise a :class:`TrainingDivergedError` when a weight or buffer of ``model`` is not
    finite: a step whose loss was still finite (1e25, say) can write NaN into the weights, and
    the loss check sees that only in the step after, which the last step of a run has not."""
    bad = non_finite_tensors(model.state_dict())
    if bad:
        raise TrainingDivergedError(
            f"{len(bad)} weight tensors are not finite after step {step} (epoch {epoch}): "
            f"{', '.join(bad[:3])}. {_advice(checkpoints)}"
        )


def diverged_outputs_error(
    err: Exception, *, step: int, epoch: int, checkpoints: Path
) -> TrainingDivergedError:
    """The error of a step whose forward met non-finite outputs (``err``) before its loss."""
    return TrainingDivergedError(f"at step {step} (epoch {epoch}), {err}. {_advice(checkpoints)}")


def divergence_error(
    total: float, parts: Mapping[str, float], *, step: int, epoch: int, checkpoints: Path
) -> TrainingDivergedError:
    """The error of a step whose summed loss ``total`` is not finite (on this process, or, when
    ``total`` is finite here, on another process of a distributed training).

    Args:
        total: the summed loss of the step; ``parts`` the named losses that were summed.
        step: the 1-based number of that step; ``epoch`` its 0-based epoch.
        checkpoints: the folder whose ``last.pt`` (saved before this step) stays as it is.
    """
    if math.isfinite(total):
        what = f"the loss of another process is not finite at step {step} (epoch {epoch})"
    else:
        bad = [f"{k}={v}" for k, v in parts.items() if not math.isfinite(v)]
        what = (
            f"the loss is {total} at step {step} (epoch {epoch}); not finite: "
            f"{', '.join(bad) or 'no single part (their sum overflowed)'}"
        )
    return TrainingDivergedError(f"{what}. {_advice(checkpoints)}")


def check_finite_loss(
    total: float, parts: Mapping[str, float], *, step: int, epoch: int, checkpoints: Path
) -> None:
    """Raise :func:`divergence_error` when ``total`` is not finite (one process)."""
    if not math.isfinite(total):
        raise divergence_error(total, parts, step=step, epoch=epoch, checkpoints=checkpoints)


class DivergenceGuard:
    """The training loop's three checks for a diverged run, each raising a
    :class:`TrainingDivergedError` that is first written to the run log (``log.write``):
    a non-finite loss (:meth:`loss`, before the optimizer step), non-finite outputs met before
    the loss (:meth:`outputs`), and non-finite weights (:meth:`weights`, before they are
    evaluated or saved)."""

    def __init__(self, *, log: Any, checkpoints: Path) -> None:
        self.log, self.checkpoints = log, checkpoints

    def _raise(self, error: TrainingDivergedError, step: int) -> None:
        self.log.write({"type": "diverged", "step": step, "message": str(error)})
        raise error

    def loss(
        self, total: float, parts: Mapping[str, float], *, step: int, epoch: int, anywhere: bool
    ) -> None:
        """Raise when ``anywhere`` (the loss is not finite on some process)."""
        if anywhere:
            where = dict(step=step, epoch=epoch, checkpoints=self.checkpoints)
            self._raise(divergence_error(total, parts, **where), step)

    @contextmanager
    def outputs(self, *, step: int, epoch: int) -> Iterator[None]:
        """Turn a :class:`~cod_core.errors.NonFiniteOutputError` inside into a divergence."""
        try:
            yield
        except NonFiniteOutputError as err:
            where = dict(step=step, epoch=epoch, checkpoints=self.checkpoints)
            self._raise(diverged_outputs_error(err, **where), step)

    def weights(self, models: Sequence[nn.Module], *, step: int, epoch: int) -> None:
        """Raise when a weight or buffer of one of ``models`` is not finite."""
        try:
            for model in models:
                check_finite_weights(model, step=step, epoch=epoch, checkpoints=self.checkpoints)
        except TrainingDivergedError as error:
            self._raise(error, step)
