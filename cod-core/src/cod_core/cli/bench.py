"""``cod bench``: benchmarks. Plugins add theirs as sub-commands of this group."""

from __future__ import annotations

import click
from rich.console import Console
from rich.table import Table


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
            key, justify="right" if key.endswith(("_ms", "batch", "parameters")) else "left"
        )
    for row in rows:
        values = (row.get(k) for k in keys)
        table.add_row(*(f"{v:.1f}" if isinstance(v, float) else str(v) for v in values))
    Console().print(table)


@click.group("bench")
def bench() -> None:
    """Speed benchmarks (CPU unless stated)."""


@bench.command("rtdetr")
@click.option("--quick", is_flag=True, help="Fewer repetitions.")
def bench_rtdetr(quick: bool) -> None:
    """RT-DETR latency (R18 at 640×192 and 640×640, batch 1) and the tiny preset's training step."""
    from cod_core.rtdetr.benchmark import run_benchmark

    columns = ["name", "batch", "median_ms", "min_ms", "threads"]
    print_rows(
        "RT-DETR on CPU (median / min of repeated runs)",
        run_benchmark(quick=quick),
        columns=columns,
    )
