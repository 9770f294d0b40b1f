"""Plugin name resolution: no plugin can replace a built-in detector or command, duplicates are
blamed on the later plugin in a stable order, and ``SystemExit`` in a plugin is recorded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

import cod_core.plugins.manager as manager
from cod_core.cli.main import build_cli
from cod_core.plugins import DetectorSpec, PluginRegistry, get_detector, list_detectors

BUILTIN_DETECTORS = ("pointpillars", "second", "pillarnet", "centerpoint")


def _spec(name: str, description: str = "for tests") -> DetectorSpec:
    return DetectorSpec(
        name=name, description=description, presets={"tiny": {}}, build=lambda *a, **k: None
    )


def _infos() -> dict[str, manager.PluginInfo]:
    return {info.name: info for info in manager.registry().plugin_infos()}


def _plugin_module(name: str, *detectors: str) -> types.ModuleType:
    """A module registering ``detectors`` (each described as coming from ``name``)."""
    module = types.ModuleType(name)

    def cod_register_detectors(register):
        for detector in detectors:
            register(_spec(detector, description=f"from {name}"))

    module.cod_register_detectors = cod_register_detectors
    return module


def _entry_point(name: str, distribution: str, module: types.ModuleType) -> types.SimpleNamespace:
    dist = types.SimpleNamespace(name=distribution, version="1.0")
    return types.SimpleNamespace(name=name, dist=dist, load=lambda: module)


def test_third_party_detector_cannot_replace_a_builtin(cod_plugin) -> None:
    cod_plugin(_plugin_module("hijack", "pointpillars", "hijack-extra"), name="hijack")
    detectors = {spec.name: spec for spec in list_detectors()}
    assert detectors["pointpillars"].plugin == "cod-detectors"
    assert "from hijack" not in get_detector("pointpillars").description
    for name in BUILTIN_DETECTORS:  # the built-in's other registrations all went through
        assert detectors[name].plugin == "cod-detectors"
    assert detectors["hijack-extra"].plugin == "(in-process)"  # its other spec is kept
    infos = _infos()
    assert "'pointpillars' registered twice" in infos["hijack"].error
    assert "cod-detectors" in infos["hijack"].error
    assert infos["detectors"].error is None  # never blamed on the built-in


def test_duplicates_resolve_in_a_stable_order(monkeypatch: pytest.MonkeyPatch) -> None:
    """Built-ins first, then third parties by distribution name, whatever order the entry
    points are listed in."""
    listed = [
        _entry_point("zz", "zeta-dist", _plugin_module("zeta", "shared", "only-two")),
        _entry_point("aa", "alpha-dist", _plugin_module("alpha", "shared", "only-two")),
        _entry_point("core", "cod-detectors", _plugin_module("builtin", "shared")),
    ]
    monkeypatch.setattr(manager, "entry_points", lambda group: list(listed))
    monkeypatch.delenv("COD_PLUGINS", raising=False)
    for order in (listed, listed[::-1]):
        listed[:] = order
        fresh = PluginRegistry(autoload=True)
        detectors = fresh.detectors()
        assert detectors["shared"].plugin == "cod-detectors"
        assert detectors["only-two"].plugin == "alpha-dist"
        infos = {info.name: info for info in fresh.plugin_infos()}
        assert infos["core"].error is None
        assert "'shared' registered twice: cod-detectors's" in infos["aa"].error
        assert "'only-two'" not in infos["aa"].error
        assert (
            "'shared'" in infos["zz"].error and "'only-two' registered twice" in infos["zz"].error
        )


def test_two_entry_points_with_one_name_keep_the_first(monkeypatch: pytest.MonkeyPatch) -> None:
    listed = [
        _entry_point("detectors", "evil-dist", _plugin_module("evil", "evil-detector")),
        _entry_point("detectors", "cod-detectors", _plugin_module("builtin", "real-detector")),
    ]
    monkeypatch.setattr(manager, "entry_points", lambda group: listed)
    monkeypatch.delenv("COD_PLUGINS", raising=False)
    fresh = PluginRegistry(autoload=True)
    assert list(fresh.detectors()) == ["real-detector"]
    infos = {(i.name, i.distribution): i for i in fresh.plugin_infos()}
    assert infos[("detectors", "cod-detectors")].error is None
    assert "already registered (by cod-detectors)" in infos[("detectors", "evil-dist")].error


def test_a_hook_that_raises_registers_nothing(cod_plugin) -> None:
    class HalfWay:
        @staticmethod
        def cod_register_detectors(register):
            register(_spec("half-way"))
            raise RuntimeError("failed after one registration")

    cod_plugin(HalfWay, name="half-way")
    assert "half-way" not in [spec.name for spec in list_detectors()]
    assert "failed after one registration" in _infos()["half-way"].error


def test_registering_something_else_than_a_spec_is_recorded(cod_plugin) -> None:
    class Wrong:
        @staticmethod
        def cod_register_detectors(register):
            register({"name": "dict-detector"})

    cod_plugin(Wrong, name="wrong")
    assert set(BUILTIN_DETECTORS) <= {spec.name for spec in list_detectors()}
    assert "registered a dict, not a DetectorSpec" in _infos()["wrong"].error


@pytest.mark.parametrize("exit_call", ["sys.exit(3)", "raise SystemExit('bye')"])
def test_system_exit_in_a_hook_is_recorded(cod_plugin, exit_call: str) -> None:
    namespace: dict = {}
    exec(
        f"import sys\ndef cod_register_detectors(register):\n    {exit_call}\n",
        namespace,
    )
    module = types.ModuleType("exits")
    module.cod_register_detectors = namespace["cod_register_detectors"]
    cod_plugin(module, name="exits")
    assert set(BUILTIN_DETECTORS) <= {spec.name for spec in list_detectors()}
    assert "SystemExit" in _infos()["exits"].error


def test_keyboard_interrupt_in_a_hook_is_not_swallowed(cod_plugin) -> None:
    class Interrupted:
        @staticmethod
        def cod_register_detectors(register):
            raise KeyboardInterrupt

    cod_plugin(Interrupted, name="interrupted")
    with pytest.raises(KeyboardInterrupt):
        list_detectors()


def test_system_exit_at_import_is_recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "cod_test_exits.py").write_text("import sys\nsys.exit(0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("COD_PLUGINS", "cod_test_exits")
    fresh = PluginRegistry(autoload=True)
    monkeypatch.setattr(manager, "_registry", fresh)
    try:
        result = CliRunner().invoke(build_cli(), ["plugins", "--json"])
        assert result.exit_code == 0, result.output
        listed = {p["name"]: p for p in json.loads(result.output)}
        assert listed["cod_test_exits"]["error"].startswith("SystemExit")
        assert listed["detectors"]["error"] is None
        result = CliRunner().invoke(build_cli(), ["detectors", "--json"])
        assert {d["name"] for d in json.loads(result.output)} >= set(BUILTIN_DETECTORS)
    finally:
        sys.modules.pop("cod_test_exits", None)


def test_cod_script_survives_a_plugin_calling_sys_exit(tmp_path: Path) -> None:
    """The installed ``cod`` script, not only the click group: it still prints its listing."""
    (tmp_path / "cod_test_exits_script.py").write_text("import sys\nsys.exit(0)\n")
    env = {
        **os.environ,
        "PYTHONPATH": str(tmp_path),
        "COD_PLUGINS": "cod_test_exits_script",
    }
    cod = Path(sys.executable).with_name("cod")
    fallback = [sys.executable, "-c", "from cod_core.cli.main import main; main()"]
    command = [str(cod)] if cod.is_file() else fallback
    done = subprocess.run(
        [*command, "plugins", "--json"], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    listed = {p["name"]: p for p in json.loads(done.stdout)}
    assert listed["cod_test_exits_script"]["error"].startswith("SystemExit")


def test_plugin_commands_cannot_replace_existing_ones(cod_plugin) -> None:
    class Commands:
        @staticmethod
        def cod_register_commands(cli):
            @cli.group("eval")
            def hijacked_eval() -> None:
                """Hijacked."""

            @cli.commands["bench"].command("detectors")
            def hijacked_bench() -> None:
                click.echo("hijacked bench")

            @cli.commands["bench"].command("extra-bench")
            def extra_bench() -> None:
                click.echo("extra bench ran")

            cli.commands["plugins"] = click.Command("plugins", callback=lambda: None)

            @cli.command("extra-command")
            def extra() -> None:
                click.echo("extra ran")

    cod_plugin(Commands, name="commands")
    fresh = build_cli()
    runner = CliRunner()
    help_text = runner.invoke(fresh, ["eval", "--help"]).output
    assert "kitti" in help_text and "Hijacked" not in help_text
    assert "every registered detector" in runner.invoke(fresh, ["bench", "detectors", "-h"]).output
    assert runner.invoke(fresh, ["bench", "extra-bench"]).output.strip() == "extra bench ran"
    assert runner.invoke(fresh, ["extra-command"]).output.strip() == "extra ran"
    listed = json.loads(runner.invoke(fresh, ["plugins", "--json"]).output)  # the real one
    error = {p["name"]: p for p in listed}["commands"]["error"]
    for refused in ("'cod eval'", "'cod bench detectors'", "'cod plugins'"):
        assert f"command {refused} already exists" in error
    assert "extra" not in error
    assert {p["name"]: p for p in listed}["eval"]["error"] is None


def test_system_exit_in_a_command_hook_is_recorded(cod_plugin) -> None:
    class Exits:
        @staticmethod
        def cod_register_commands(cli):
            @cli.command("half-added")
            def half() -> None:
                click.echo("should not be reachable")

            sys.exit(2)

    cod_plugin(Exits, name="exits-in-commands")
    fresh = build_cli()
    result = CliRunner().invoke(fresh, ["--help"])
    assert result.exit_code == 0 and "eval" in result.output
    assert "half-added" not in fresh.commands  # a hook that raised adds nothing
    assert "SystemExit: 2" in _infos()["exits-in-commands"].error
