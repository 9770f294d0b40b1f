"""``cod train`` options: a data root is passed on as it is (quotes, backslashes, spaces), as
``cod bench train`` passes its own."""

from __future__ import annotations

import tomllib

import pytest
from click.testing import CliRunner

from cod_core.cli.main import build_cli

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
