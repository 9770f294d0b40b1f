"""``cod bench``: benchmarks. Plugins add theirs as sub-commands of this group.

Every benchmark here repeats each timing and reports the median, shows progress on stderr while
it runs (a rich bar on a terminal, one line per step otherwise) and ends with the load average
before and after, as ``cod-eval``'s benchmark does: on a shared machine the load explains a
slow figure.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

#: ``progress(done, total, label)``: ``done`` of ``total`` steps finished, ``label`` the next one
ProgressCallback = Callable[[int, int, str], None]


def print_rows(title: str, rows: list[dict], *, columns: list[str] | None = None) -> None:
    """Print benchmark rows (dicts with the same keys) as a rich table.

    ``columns`` picks and orders the columns (default: all); a column empty in every row is left
    out, so the table fits a terminal.
    """
    keys = columns or (list(rows[0]) if rows else [])
    keys = [k for k in keys if any(row.get(k) not in (None, "") for row in rows)]
    table = Table(title=title)
    for key in keys:
        table.add_column(
            key,
            justify="right" if key.endswith(("_ms", "batch", "parameters", "runs")) else "left",
        )
    for row in rows:
        values = (row.get(k) for k in keys)
        table.add_row(*(f"{v:.1f}" if isinstance(v, float) else str(v) for v in values))
    Console().print(table)


@contextmanager
def progress_reporter(console: Console) -> Iterator[ProgressCallback]:
    """A :data:`ProgressCallback` drawing a transient rich bar on ``console`` (a terminal), or
    writing one ``[done/total] label`` line per step to it otherwise (CI logs)."""
    if not console.is_terminal:

        def log(done: int, total: int, label: str) -> None:
            if done < total:
                console.print(f"[{done + 1}/{total}] {label}", highlight=False)

        yield log
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, TimeElapsedColumn(), console=console, transient=True) as bar:
        task = bar.add_task("benchmark", total=None)

        def update(done: int, total: int, label: str) -> None:
            bar.update(task, completed=done, total=total, description=label)

        yield update


def machine_line(load_before: Sequence[float], load_after: Sequence[float]) -> str:
    """One line on the machine a benchmark ran on: load average (1, 5, 15 min) before and after,
    CPU count and torch's thread count."""
    import torch  # here, so that ``cod --help`` does not import torch

    def fmt(load: Sequence[float]) -> str:
        return " ".join(f"{v:.2f}" for v in load)

    return (
        f"load average {fmt(load_before)} before, {fmt(load_after)} after; "
        f"{os.cpu_count()} CPUs, torch threads {torch.get_num_threads()}"
    )


def run_and_print(
    run: Callable[[ProgressCallback], list[dict]],
    *,
    title: str | Callable[[list[dict]], str],
    columns: list[str],
) -> list[dict]:
    """Run a benchmark with progress on stderr, print its table and the machine line.

    Args:
        run: the benchmark, called with a :data:`ProgressCallback`; returns one dict per row.
        title: the table's title, or a function of the rows giving it.
        columns: the columns shown, in order.
    """
    load_before = os.getloadavg()
    with progress_reporter(Console(stderr=True)) as progress:
        rows = run(progress)
    print_rows(title(rows) if callable(title) else title, rows, columns=columns)
    click.echo(machine_line(load_before, os.getloadavg()))
    return rows


@click.command("rtdetr")
@click.option("--quick", is_flag=True, help="Fewer repetitions (3 runs) and no fused variants.")
def bench_rtdetr(quick: bool) -> None:
    """RT-DETR latency (R18 at 640×192 and 640×640, batch 1) and the tiny preset's training step."""
    from cod_core.rtdetr.benchmark import run_benchmark

    run_and_print(
        lambda progress: run_benchmark(quick=quick, progress=progress),
        title="RT-DETR on CPU (median / min of repeated runs)",
        columns=["name", "batch", "median_ms", "min_ms", "runs", "threads"],
    )


@click.command("cod")
@click.option("--quick", is_flag=True, help="Fewer repetitions (4 runs), tiny preset only.")
@click.option("--detector", default="pointpillars", show_default=True, help="3D detector name.")
def bench_cod(quick: bool, detector: str) -> None:
    """COD forward latency vs the same 3D detector and RT-DETR run separately (overhead %)."""
    from cod_core.errors import UnknownPluginError
    from cod_core.fusion.benchmark import run_benchmark

    presets = ("tiny",) if quick else ("tiny", "kitti")
    try:
        run_and_print(
            lambda progress: run_benchmark(
                detector=detector, presets=presets, quick=quick, progress=progress
            ),
            title="COD vs detector + RT-DETR separately, CPU (median of alternating runs)",
            columns=["name", "queries", "cod_ms", "separate_ms", "overhead_%", "runs"],
        )
    except UnknownPluginError as error:
        raise click.ClickException(str(error)) from None


def make_bench_group() -> click.Group:
    """A new ``bench`` group holding the core benchmarks (plugins add theirs to it)."""
    group = _BenchGroup("bench", help="Speed benchmarks (CPU unless stated).")
    group.add_command(bench_rtdetr)
    group.add_command(bench_cod)
    return group


class _BenchGroup(click.Group):
    """The ``bench`` group; ``train`` (which imports the engine, and so torch) loads when asked for,
    so that building the ``cod`` command stays fast."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*self.commands, "train"})

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name == "train" and name not in self.commands:
            from cod_core.engine.benchmark import bench_train_command

            self.add_command(bench_train_command, name)
        return self.commands.get(name)
