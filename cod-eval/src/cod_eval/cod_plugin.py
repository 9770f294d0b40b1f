"""cod plugin (entry point ``cod: eval``): adds ``cod eval kitti|cp`` to the ``cod`` command.

A plain function: the cod plugin manager accepts ``cod_*`` functions without a marker, so
this module imports neither pluggy nor cod_core.
"""

from __future__ import annotations

import click

__all__ = ["cod_register_commands"]


def cod_register_commands(cli: click.Group) -> None:
    """Add the ``eval`` group (``kitti`` and ``cp``) to the click group ``cli``."""
    from cod_eval.cli import cp_command, kitti_command

    group = click.Group(
        name="eval", help="KITTI AP (official devkit protocol) and Consistency Precision."
    )
    group.add_command(kitti_command)
    group.add_command(cp_command)
    cli.add_command(group)
