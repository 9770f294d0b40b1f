"""A training whose loss is no longer a finite number stops, in one line, before the optimizer
step that would write NaN into the weights (detectron2's trainer checks the same).

Without it a diverged run goes on to its last step, saves NaN weights and is scored as a model
that finds nothing: a silently wrong number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from cod_core.errors import TrainingDivergedError

__all__ = ["TrainingDivergedError", "check_finite_loss", "divergence_error"]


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
    return TrainingDivergedError(
        f"{what}. The training stopped without saving; {checkpoints / 'last.pt'} is from "
        "before, if any. The same seeded run diverges at the same step again: lower "
        "optimization.lr (cod train --set optimization.lr=...), or look for broken training "
        "frames"
    )


def check_finite_loss(
    total: float, parts: Mapping[str, float], *, step: int, epoch: int, checkpoints: Path
) -> None:
    """Raise :func:`divergence_error` when ``total`` is not finite (one process)."""
    if not math.isfinite(total):
        raise divergence_error(total, parts, step=step, epoch=epoch, checkpoints=checkpoints)
