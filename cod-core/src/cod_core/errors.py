"""Error types of COD: bad input anywhere, an unknown plugin name, a diverged training.

Every error raised for a user's file says which file (and, where it applies, which key or
line) and what is wrong, in one line.
"""

from __future__ import annotations

import os
from os import PathLike

#: said where a name is unknown because entry points were not loaded
AUTOLOAD_OFF_NOTE = (
    "COD_DISABLE_PLUGIN_AUTOLOAD is set, so no installed plugin is loaded, not even the built-in"
    " detectors, datasets and commands; COD_PLUGINS=module,... loads named ones"
)


def autoload_off_note() -> str:
    """`` (<AUTOLOAD_OFF_NOTE>)`` when plugin autoloading is switched off, else ``""``."""
    return f" ({AUTOLOAD_OFF_NOTE})" if os.environ.get("COD_DISABLE_PLUGIN_AUTOLOAD") else ""


class CodInputError(ValueError):
    """Bad input data: a malformed file, a missing key, NaN coordinates, a wrong shape."""

    def __init__(self, message: str, *, path: str | PathLike[str] | None = None) -> None:
        self.path = None if path is None else str(path)
        super().__init__(f"{self.path}: {message}" if self.path else message)


class UnknownPluginError(KeyError):
    """A detector or dataset name that no plugin registered; the message lists the known names."""

    def __init__(self, kind: str, name: str, known: list[str]) -> None:
        self.kind, self.name, self.known = kind, name, known
        listing = ", ".join(sorted(known)) if known else "(none registered)"
        message = f"unknown {kind} {name!r}; registered {kind}s: {listing}"
        super().__init__(message + autoload_off_note())

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class TrainingDivergedError(FloatingPointError):
    """A training step's loss is NaN or infinite; the message names the step and the parts
    (raised by the engine before the optimizer step, so no NaN weights are saved)."""


class NonFiniteOutputError(FloatingPointError):
    """A model's outputs hold NaN or infinity where they are matched to targets (RT-DETR's
    Hungarian matcher); in training the engine reports it as a diverged step."""
