"""``cod bench``: benchmarks. Plugins add theirs as sub-commands of this group."""

from __future__ import annotations

import click
from rich.console import Console
from rich.table import Table


def print_rows(title: str, rows: list[dict]) -> None:
    """Print benchmark rows (dicts with the same keys) as a rich table."""
    table = Table(title=title)
    keys = list(rows[0]) if rows else []
    for key in keys:
        table.add_column(key)
    for row in rows:
        table.add_row(*(f"{v:.3f}" if isinstance(v, float) else str(v) for v in row.values()))
    Console().print(table)


@click.group("bench")
def bench() -> None:
    """Speed benchmarks (CPU unless stated)."""


@bench.command("rtdetr")
@click.option("--quick", is_flag=True, help="Fewer repetitions.")
def bench_rtdetr(quick: bool) -> None:
    """RT-DETR latency (R18 at 640×192 and 640×640, batch 1) and the tiny preset's training step."""
    from cod_core.rtdetr.benchmark import run_benchmark

    print_rows("RT-DETR on CPU", run_benchmark(quick=quick))
