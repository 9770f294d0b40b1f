"""How the ``cod-eval`` commands meet bad input: one line naming the file, exit status 1.

- :func:`clean_errors` turns :class:`KittiFormatError`, ``ValueError`` and every ``OSError``
  raised while evaluating into a one-line click error, and records warnings instead of
  letting them reach stderr; :func:`print_messages` prints them as one ``Warning:`` line
  each and fails when no frame has a result file.
- :func:`check_targets` checks ``--json``, ``--markdown`` and ``--plot-dir`` (and
  matplotlib) before any work; :func:`write_reports` turns a late write error into a line.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import click

from cod_eval.atomic import check_dir_target, check_file_target
from cod_eval.kitti_columns import KittiFormatError
from cod_eval.kitti_dirs import NoResultsWarning
from cod_eval.results import CPResult, KittiResult

__all__ = [
    "CollectedWarnings",
    "check_targets",
    "clean_errors",
    "finite_threshold",
    "os_error_line",
    "print_messages",
    "write_reports",
]


def os_error_line(err: OSError) -> str:
    """``FILE: problem`` for an OSError (``[Errno 13] Permission denied: 'x'`` → ``x: ...``)."""
    if err.filename is None:
        return err.strerror or str(err)
    where = f"{err.filename} -> {err.filename2}" if err.filename2 else str(err.filename)
    return f"{where}: {err.strerror or err}"


class CollectedWarnings:
    """What the evaluation block left behind: no-result warnings and numpy's complaints."""

    def __init__(self) -> None:
        self.no_results: list[str] = []
        self.numeric: list[str] = []


@contextmanager
def clean_errors() -> Iterator[CollectedWarnings]:
    """Turn input and file errors into one-line click errors; record warnings instead of
    letting them reach stderr (the caller prints them as one line each)."""
    collected = CollectedWarnings()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield collected
    except (KittiFormatError, ValueError) as err:
        raise click.ClickException(str(err)) from None
    except OSError as err:
        raise click.ClickException(os_error_line(err)) from None
    for item in caught:
        if issubclass(item.category, NoResultsWarning):
            collected.no_results.append(str(item.message))
        elif (
            issubclass(item.category, RuntimeWarning) and str(item.message) not in collected.numeric
        ):
            collected.numeric.append(str(item.message))


def print_messages(result: KittiResult | CPResult, collected: CollectedWarnings) -> None:
    """The result's messages and numpy's warnings as one ``Warning:`` line each; exit 1
    (after them) when no frame has a result file."""
    for message in result.messages:
        if message not in collected.no_results:
            click.echo(f"Warning: {message}", err=True)
    for message in collected.numeric:
        click.echo(
            f"Warning: numpy reported {message!r} during evaluation (extreme input values?)",
            err=True,
        )
    if collected.no_results:
        raise click.ClickException(collected.no_results[0])


def check_targets(json_out: Path | None, md_out: Path | None, plot_dir: Path | None = None) -> None:
    """Fail before any work when a report cannot be written (or matplotlib is missing)."""
    try:
        for path in (json_out, md_out):
            if path is not None:
                check_file_target(path)
        if plot_dir is not None:
            check_dir_target(plot_dir)
    except OSError as err:
        raise click.ClickException(os_error_line(err)) from None
    if plot_dir is not None:
        from cod_eval.plots import PlotUnavailableError, require_matplotlib

        try:
            require_matplotlib()
        except PlotUnavailableError as err:
            raise click.ClickException(str(err)) from None


def write_reports(write: Callable[[], Any]) -> None:
    try:
        write()
    except OSError as err:
        raise click.ClickException(os_error_line(err)) from None


def finite_threshold(
    ctx: click.Context, param: click.Parameter, value: float | None
) -> float | None:
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"must be a finite number, got {value}")
    return value


# Paths are checked by the loaders and check_targets (exit 1, one line), not by click.
