"""The plugin system: in-test plugins, broken plugins, unknown names, misspelled hooks, the CLI."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pluggy
import pytest
from click.testing import CliRunner

import cod_core.plugins.manager as manager
from cod_core.cli.main import build_cli, cli
from cod_core.errors import UnknownPluginError
from cod_core.plugins import DetectorSpec, PluginRegistry, get_detector, hookimpl, list_detectors


def _spec(name: str) -> DetectorSpec:
    return DetectorSpec(
        name=name, description=f"{name} for tests", presets={"tiny": {}}, build=lambda *a, **k: None
    )


class MarkedPlugin:
    @hookimpl
    def cod_register_detectors(self, register):
        register(_spec("marked-detector"))


class PrefixPlugin:
    """Unmarked, but named ``cod_*``: taken as a hook implementation."""

    @staticmethod
    def cod_register_detectors(register):
        register(_spec("prefix-detector"))


class MisspelledPlugin:
    @staticmethod
    def cod_register_detector(register):  # missing the final "s"
        register(_spec("never"))


def test_in_test_plugin_appears_in_cod_detectors(cod_plugin) -> None:
    cod_plugin(MarkedPlugin(), name="marked")
    cod_plugin(PrefixPlugin, name="prefix")
    names = [spec.name for spec in list_detectors()]
    assert "marked-detector" in names and "prefix-detector" in names
    assert get_detector("marked-detector").plugin == "(in-process)"
    result = CliRunner().invoke(cli, ["detectors", "--json"])
    assert result.exit_code == 0, result.output
    listed = {d["name"]: d for d in json.loads(result.output)}
    assert listed["prefix-detector"]["presets"] == ["tiny"]


def test_fixture_removes_plugin_after_test() -> None:
    assert "marked-detector" not in [spec.name for spec in list_detectors()]


def test_unknown_detector_lists_registered_names(cod_plugin) -> None:
    cod_plugin(MarkedPlugin(), name="marked")
    with pytest.raises(UnknownPluginError) as info:
        get_detector("no-such-detector")
    message = str(info.value)
    assert (
        "no-such-detector" in message
        and "marked-detector" in message
        and "registered detectors" in message
    )


def test_misspelled_hook_is_rejected(cod_plugin) -> None:
    with pytest.raises(pluggy.PluginValidationError, match="cod_register_detector"):
        cod_plugin(MisspelledPlugin, name="misspelled")
    assert "misspelled" not in [info.name for info in manager.registry().plugin_infos()]


def test_broken_plugin_is_reported_and_others_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "cod_test_broken.py").write_text(
        "raise RuntimeError('this plugin is broken on purpose')\n"
    )
    (tmp_path / "cod_test_good.py").write_text(
        textwrap.dedent("""
        from cod_core.plugins import DetectorSpec

        def cod_register_detectors(register):
            register(DetectorSpec(name="good-detector", description="works", presets={"tiny": {}},
                                  build=lambda *a, **k: None))
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("COD_PLUGINS", "cod_test_broken,cod_test_good")
    monkeypatch.setenv("COD_DISABLE_PLUGIN_AUTOLOAD", "1")
    fresh = PluginRegistry()
    monkeypatch.setattr(manager, "_registry", fresh)
    assert [spec.name for spec in list_detectors()] == ["good-detector"]  # no entry points loaded
    infos = {info.name: info for info in fresh.plugin_infos()}
    assert "this plugin is broken on purpose" in infos["cod_test_broken"].error
    assert infos["cod_test_good"].error is None and infos["cod_test_good"].hooks == [
        "cod_register_detectors"
    ]
    result = CliRunner().invoke(cli, ["plugins", "--json"])
    assert result.exit_code == 0, result.output
    listed = {p["name"]: p for p in json.loads(result.output)}
    assert "RuntimeError" in listed["cod_test_broken"]["error"]
    for module in ("cod_test_broken", "cod_test_good"):
        sys.modules.pop(module, None)


def test_hook_that_raises_is_recorded_not_fatal(cod_plugin) -> None:
    class Raising:
        @staticmethod
        def cod_register_detectors(register):
            raise RuntimeError("boom in register")

    cod_plugin(Raising, name="raising")
    cod_plugin(PrefixPlugin, name="prefix")
    assert "prefix-detector" in [spec.name for spec in list_detectors()]
    info = {i.name: i for i in manager.registry().plugin_infos()}["raising"]
    assert "boom in register" in info.error


def test_duplicate_detector_name_is_reported(cod_plugin) -> None:
    cod_plugin(PrefixPlugin, name="prefix-a")

    class Again:
        @staticmethod
        def cod_register_detectors(register):
            register(_spec("prefix-detector"))

    cod_plugin(Again, name="prefix-b")
    list_detectors()
    info = {i.name: i for i in manager.registry().plugin_infos()}["prefix-b"]
    assert "registered twice" in info.error


def test_autoload_disabled_loads_no_entry_points(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COD_DISABLE_PLUGIN_AUTOLOAD", "1")
    monkeypatch.delenv("COD_PLUGINS", raising=False)
    assert PluginRegistry().plugin_infos() == []


def test_cli_version_and_help() -> None:
    runner = CliRunner()
    result = runner.invoke(cli, ["--version"])
    assert result.exit_code == 0 and "cod-core" in result.output
    result = runner.invoke(cli, ["--help"])
    assert result.exit_code == 0
    for command in ("plugins", "detectors", "datasets", "bench"):
        assert command in result.output


def test_plugin_command_appears_in_help(cod_plugin) -> None:
    import click

    class Commands:
        @staticmethod
        def cod_register_commands(cli):
            @cli.command("hello-plugin")
            def hello() -> None:
                """Say hello from a plugin."""
                click.echo("hello from a plugin")

    cod_plugin(Commands, name="commands")
    fresh = build_cli()  # a new tree: the process-wide one has its plugin commands already
    result = CliRunner().invoke(fresh, ["hello-plugin"])
    assert result.exit_code == 0 and "hello from a plugin" in result.output
    assert "hello-plugin" in CliRunner().invoke(fresh, ["--help"]).output
    assert "hello-plugin" not in cli.commands


def test_with_autoload_off_unknown_names_say_why(monkeypatch) -> None:
    """``COD_DISABLE_PLUGIN_AUTOLOAD=1`` also drops the built-in detectors, datasets and
    commands; before, ``cod eval`` said only "No such command" and ``cod train`` "registered
    detectors: (none registered)"."""
    import subprocess

    from cod_core.errors import UnknownPluginError

    monkeypatch.setenv("COD_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert "COD_DISABLE_PLUGIN_AUTOLOAD is set" in str(UnknownPluginError("detector", "x", []))
    cod = str(Path(sys.executable).parent / "cod")
    result = subprocess.run([cod, "eval", "a", "b"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "No such command 'eval'" in result.stderr
    assert "COD_DISABLE_PLUGIN_AUTOLOAD is set" in result.stderr
    monkeypatch.delenv("COD_DISABLE_PLUGIN_AUTOLOAD")
    assert "COD_DISABLE_PLUGIN_AUTOLOAD" not in str(UnknownPluginError("detector", "x", []))
