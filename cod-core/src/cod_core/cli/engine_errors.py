"""One-line errors of ``cod train`` and ``cod predict``: bad input becomes ``Error: <line>`` and
exit status 1, never a traceback."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import NoReturn

import click

from cod_core.errors import CodInputError, TrainingDivergedError, UnknownPluginError

__all__ = ["fail", "input_errors"]


def fail(message: str) -> NoReturn:
    raise click.ClickException(message)


@contextmanager
def input_errors() -> Iterator[None]:
    """Turn the engine's input errors, unreadable files and a diverged training into one-line
    click errors."""
    try:
        yield
    except (CodInputError, UnknownPluginError, TrainingDivergedError) as err:
        fail(str(err).splitlines()[0] if str(err) else type(err).__name__)
    except OSError as err:
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        fail(f"{where}{err.strerror or err}")
