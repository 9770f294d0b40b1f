"""A training whose loss is no longer a finite number stops, in one line, before the step that
would write NaN into the weights (detectron2's trainer does the same check).

Without it a diverged run goes on to its last step, saves NaN weights and is scored as a model
that finds nothing: a silently wrong number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path


class TrainingDivergedError(FloatingPointError):
    """The loss of a training step is NaN or infinite; the message names the step and the parts."""


def check_finite_loss(
    total: float, parts: Mapping[str, float], *, step: int, epoch: int, checkpoints: Path
) -> None:
    """Raise :class:`TrainingDivergedError` when ``total`` (the step's summed loss) is not finite.

    Args:
        total: the summed loss of the step about to be taken (before its backward pass).
        parts: the named losses that were summed.
        step: the 1-based number of that step; ``epoch`` its 0-based epoch.
        checkpoints: the folder whose ``last.pt`` (saved before this step) stays as it is.
    """
    if math.isfinite(total):
        return
    bad = [f"{k}={v}" for k, v in parts.items() if not math.isfinite(v)]
    raise TrainingDivergedError(
        f"the loss is {total} at step {step} (epoch {epoch}); not finite: "
        f"{', '.join(bad) or 'no single part (their sum overflowed)'}. "
        f"The training stopped without saving; {checkpoints / 'last.pt'} is from before, if any. "
        "Lower optimization.lr, or look for broken training frames"
    )
