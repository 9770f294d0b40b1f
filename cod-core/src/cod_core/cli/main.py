"""``cod``: the command line of COD. Plugins add sub-commands through ``cod_register_commands``.

:func:`build_cli` makes an independent command tree (core commands plus, on first use, every
plugin's); ``cli`` is the one the ``cod`` script runs. A plugin command never replaces a core
command or an earlier plugin's (see :mod:`cod_core.plugins.manager`).
"""

from __future__ import annotations

import json
from importlib.metadata import PackageNotFoundError, version

import click
from rich.console import Console
from rich.table import Table

from cod_core.cli.bench import make_bench_group
from cod_core.cli.predict import predict_command
from cod_core.cli.run import run
from cod_core.cli.train import train_command
from cod_core.errors import autoload_off_note
from cod_core.plugins import list_datasets, list_detectors, registry
from cod_core.plugins.manager import BUILTIN_DISTRIBUTIONS

COD_DISTRIBUTIONS = BUILTIN_DISTRIBUTIONS


def _versions() -> dict[str, str]:
    found = {}
    for dist in COD_DISTRIBUTIONS:
        try:
            found[dist] = version(dist)
        except PackageNotFoundError:
            continue
    return found


class PluginCommandGroup(click.Group):
    """A group that asks the plugins for their commands the first time it lists or looks one up."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._plugins_added = False

    def _add_plugin_commands(self) -> None:
        if not self._plugins_added:
            self._plugins_added = True
            registry().add_commands(self)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._add_plugin_commands()
        return super().list_commands(ctx)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        self._add_plugin_commands()
        return super().get_command(ctx, cmd_name)

    def resolve_command(self, ctx: click.Context, args: list[str]):  # type: ignore[override]
        try:
            return super().resolve_command(ctx, args)
        except click.UsageError as err:
            note = autoload_off_note()
            if note and "No such command" in err.message:
                err.message += note
            raise


def _print_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    if not value or ctx.resilient_parsing:
        return
    click.echo(" ".join(f"{dist} {ver}" for dist, ver in _versions().items()))
    ctx.exit()


@click.command("plugins")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def plugins_command(as_json: bool) -> None:
    """List the plugins: distribution, version, hooks it implements, load errors."""
    infos = registry().plugin_infos()
    if as_json:
        click.echo(json.dumps([info.to_dict() for info in infos], indent=2))
        return
    table = Table(title="cod plugins")
    for column in ("plugin", "distribution", "version", "hooks", "status"):
        table.add_column(column)
    for info in infos:
        status = f"[red]error: {info.error}[/red]" if info.error else "[green]ok[/green]"
        table.add_row(info.name, info.distribution, info.version, ", ".join(info.hooks), status)
    Console().print(table)


def _print_listing(title: str, rows: list[dict[str, str | list[str]]], as_json: bool) -> None:
    """Rows of a listing as JSON, or as a rich table (lists joined by commas)."""
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    table = Table(title=title)
    for column in rows[0] if rows else ("name",):
        table.add_column(column)
    for row in rows:
        table.add_row(*(", ".join(v) if isinstance(v, list) else v for v in row.values()))
    Console().print(table)
    if not rows:
        click.echo(f"none registered{autoload_off_note()}", err=True)


@click.command("detectors")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def detectors_command(as_json: bool) -> None:
    """List the registered 3D detectors and their presets."""
    rows = [
        {
            "name": s.name,
            "presets": sorted(s.presets),
            "plugin": s.plugin,
            "description": s.description,
        }
        for s in list_detectors()
    ]
    _print_listing("cod detectors", rows, as_json)


@click.command("datasets")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def datasets_command(as_json: bool) -> None:
    """List the registered dataset adapters."""
    rows = [
        {"name": s.name, "splits": list(s.splits), "plugin": s.plugin, "description": s.description}
        for s in list_datasets()
    ]
    _print_listing("cod datasets", rows, as_json)


def build_cli() -> PluginCommandGroup:
    """A new ``cod`` group: the core commands, a new ``bench`` group, plugins added on first use."""

    @click.group(
        "cod", cls=PluginCommandGroup, context_settings={"help_option_names": ["-h", "--help"]}
    )
    @click.option(
        "--version",
        is_flag=True,
        expose_value=False,
        is_eager=True,
        callback=_print_version,
        help="Show the versions of the installed COD packages and exit.",
    )
    def cod() -> None:
        """COD — consistency object detection: one forward pass, one id per object in LiDAR and image."""

    for command in (plugins_command, detectors_command, datasets_command, run, train_command,
                    predict_command):  # fmt: skip
        cod.add_command(command)
    cod.add_command(make_bench_group())
    return cod


cli = build_cli()


def main() -> None:
    """Console-script entry point."""
    cli()
