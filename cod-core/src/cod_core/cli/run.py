"""``cod run``: the whole benchmark on the built-in synthetic data."""

from __future__ import annotations

import sys

import click


@click.command("run", context_settings={"ignore_unknown_options": True, "allow_extra_args": True})
@click.option("--detector", default="pillarnet", show_default=True, help="Registered 3D detector.")
@click.pass_context
def run(ctx: click.Context, detector: str) -> None:
    """Train and evaluate COD and its baselines end to end (arrives with the fusion and training engine)."""
    click.echo(
        "cod run is not available yet: it needs the LiDAR-query fusion and the training engine, "
        "which are the next pieces of work. What works today: `cod data synth`, `cod data show`, "
        "`cod detectors`, `cod-eval kitti|cp`, `cod bench`.",
        err=True,
    )
    sys.exit(2)
