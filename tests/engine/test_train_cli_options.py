"""``cod train`` options: a data root is passed on as it is (quotes, backslashes, spaces), as
``cod bench train`` passes its own; ``--epochs`` that the config's max_steps would leave unused
is an error; the config's ``runtime.devices`` launches the processes ``--devices`` would."""

from __future__ import annotations

import sys
import tomllib
from types import SimpleNamespace

import pytest
from click.testing import CliRunner

from cod_core.cli.main import build_cli
from cod_core.engine import dump_toml, load_run_config

ODD = 'odd/o\'brien "synth" back\\slash dir'


def _cod(*args: str):
    return CliRunner().invoke(build_cli(), [str(a) for a in args])


def _printed(*args: str) -> dict:
    result = _cod("train", "--print-config", *args)
    assert result.exit_code == 0, result.output
    return tomllib.loads(result.output)


def test_a_data_root_with_quotes_and_backslashes_is_kept(tmp_path, monkeypatch):
    # was config.toml's root = "'odd/o'brien synth'": a folder named with the quotes
    monkeypatch.chdir(tmp_path)
    config = _printed("--data-root", ODD, "--init", "image=a'b\\c.pth")
    assert config["data"]["root"] == str(tmp_path / ODD)
    assert config["model"]["init"] == ["image=a'b\\c.pth"]


def test_bench_train_passes_its_data_root_as_it_is(tmp_path, monkeypatch):
    import cod_core.engine.config as config_module
    from cod_core.engine.benchmark import run_train_benchmark

    seen, load = [], config_module.load_run_config

    class LoadedError(Exception):
        pass

    def loaded(*args, **kwargs):
        seen.append(load(*args, **kwargs))
        raise LoadedError

    monkeypatch.setattr(config_module, "load_run_config", loaded)
    with pytest.raises(LoadedError):
        run_train_benchmark(data_root=tmp_path / ODD, detectors=["pointpillars"])
    assert seen[0]["data"]["root"] == str(tmp_path / ODD)


def _saved_run(tmp_path, *overrides: str):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.toml").write_text(dump_toml(load_run_config("tiny", overrides=overrides)))
    return out


def test_epochs_that_max_steps_would_leave_unused_is_an_error(tmp_path):
    # a resumed `--max-steps 2` run trained 2 steps with --epochs 3 and recorded epochs = 3
    out = _saved_run(tmp_path, "optimization.max_steps=2")
    result = _cod("train", "--out", out, "--resume", "--epochs", "3", "--print-config")
    assert result.exit_code != 0
    assert result.output.strip().splitlines() == [
        "Error: --epochs 3 would not be used: optimization.max_steps = 2 stops the run first; "
        "add --max-steps 0 to train by epochs"
    ]
    fresh = _cod("train", "--set", "optimization.max_steps=5", "--epochs", "2", "--print-config")
    assert "Error: --epochs 2 would not be used" in fresh.output
    by_epochs = _printed("--out", out, "--resume", "--epochs", "3", "--max-steps", "0")
    assert by_epochs["optimization"]["epochs"] == 3
    assert by_epochs["optimization"]["max_steps"] == 0
    both = _printed("--out", out, "--resume", "--epochs", "3", "--max-steps", "4")
    assert both["optimization"]["max_steps"] == 4
    assert _printed("--epochs", "3")["optimization"]["epochs"] == 3  # tiny: max_steps 0


def _runs(monkeypatch, argv: list[str]) -> list:
    """What ``cod train ARGV`` launched: ``("torchrun", devices, argv)`` or ``("train", config)``,
    with both stubbed out."""
    import cod_core.cli.train as train_cli
    import cod_core.engine

    calls: list = []
    monkeypatch.setattr(sys, "argv", ["cod", "train", *argv])
    monkeypatch.setattr(train_cli, "_launch_distributed",
                        lambda devices, args: calls.append(("torchrun", devices, args)) or 0)  # fmt: skip

    def train(config, **_):
        calls.append(("train", config))
        return SimpleNamespace(interrupted=False, steps=1, last_checkpoint="last.pt",
                               best_checkpoint=None, history=[])  # fmt: skip

    monkeypatch.setattr(cod_core.engine, "train", train)
    result = _cod("train", *argv)
    assert result.exit_code == 0, result.output
    return calls


def test_the_configs_devices_launch_torchrun_as_devices_does(tmp_path, monkeypatch):
    # `[runtime] devices = 4` in a config ran one process before
    config = tmp_path / "four.toml"
    config.write_text("[runtime]\ndevices = 2\n")
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    out = str(tmp_path / "run")
    calls = _runs(monkeypatch, ["--config", str(config), "--out", out])
    assert calls == [("torchrun", 2, ["--config", str(config), "--out", out])]
    assert _runs(monkeypatch, ["--devices", "3", "--out", out])[0][:2] == ("torchrun", 3)
    single = _runs(monkeypatch, ["--config", str(config), "--devices", "1", "--out", out])
    assert single[0][0] == "train" and single[0][1]["runtime"]["devices"] == 1
    monkeypatch.setenv("WORLD_SIZE", "2")  # under torchrun: each process trains
    under = _runs(monkeypatch, ["--config", str(config), "--out", out])
    assert under[0][0] == "train" and under[0][1]["runtime"]["devices"] == 2
    assert _printed("--config", config)["runtime"]["devices"] == 2
    assert _printed("--config", config, "--devices", "1")["runtime"]["devices"] == 1


def test_the_printed_resume_command_is_shell_quoted(tmp_path, monkeypatch):
    """A run folder with a space: the printed line could not be pasted (a tester's report)."""
    import shlex

    import cod_core.engine

    out = tmp_path / "my run"

    def stopped(config, **kwargs):
        return SimpleNamespace(interrupted=True, steps=6, last_checkpoint=out / "last.pt")

    monkeypatch.setattr(cod_core.engine, "train", stopped)
    result = _cod("train", "--data-root", tmp_path, "--out", out)
    assert result.exit_code == 130
    command = " ".join(result.output.split()).split("continue with: ")[1].rstrip(")")
    assert shlex.split(command) == ["cod", "train", "--out", str(out), "--resume"]
