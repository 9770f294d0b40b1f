"""Run configs: built-ins, ``base =`` inheritance, ``--set`` overrides, strict keys, TOML output;
calibration-noise specs; thread pools."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import torch

from cod_core.engine.config import ConfigError, dump_toml, load_run_config
from cod_core.engine.noise import parse_calibration_noise
from cod_core.engine.threads import set_thread_pools
from cod_core.errors import CodInputError


def test_builtins_and_inheritance(tmp_path):
    tiny = load_run_config("tiny")
    kitti = load_run_config("kitti")
    assert tiny["model"]["preset"] == "tiny" and kitti["model"]["preset"] == "kitti"
    assert kitti["model"]["class_names"] == ["Car", "Pedestrian", "Cyclist"]
    assert kitti["optimization"]["grad_clip"] == tiny["optimization"]["grad_clip"]  # inherited
    (tmp_path / "sub").mkdir()
    (tmp_path / "parent.toml").write_text('base = "kitti"\n[optimization]\nlr = 2e-4\n')
    (tmp_path / "sub" / "child.toml").write_text(
        'base = "../parent.toml"\nseed = 7\n[data.options]\nframes = 12\n'
    )
    child = load_run_config(tmp_path / "sub" / "child.toml")
    assert child["optimization"]["lr"] == 2e-4
    assert child["model"]["preset"] == "kitti" and child["seed"] == 7
    assert child["data"]["options"] == {"frames": 12}  # open table: free keys
    assert "base" not in child


def test_overrides_parse_toml_values_and_check_types():
    config = load_run_config(
        "tiny",
        overrides=[
            "optimization.lr=2e-4",
            "model.class_names=['Car','Cyclist']",
            "model.kind=lidar",
            "optimization.ema=true",
            "optimization.epochs=3",
            "model.overrides.num_filters=[8, 8]",
        ],
    )
    assert config["optimization"]["lr"] == 2e-4 and config["optimization"]["ema"] is True
    assert config["model"]["class_names"] == ["Car", "Cyclist"]
    assert config["model"]["kind"] == "lidar" and config["optimization"]["epochs"] == 3
    assert config["model"]["overrides"] == {"num_filters": [8, 8]}
    assert load_run_config("tiny", overrides=["optimization.lr=1"])["optimization"]["lr"] == 1.0


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("optimization.lrr=1e-3", "unknown key 'optimization.lrr'"),
        ("nonsense=1", "unknown key 'nonsense'"),
        ("optimization.epochs=ten", "optimization.epochs must be an integer"),
        ("model.kind=fusion", "model.kind must be one of cod, lidar, image"),
        ("optimization.lr", "not of the form key=value"),
        ("optimization.batch_size=0", "batch_size must be >= 1"),
        ("optimization=3", "optimization must be a table"),
        # before, a duplicated class trained and then failed in the evaluation, saving nothing
        ("model.class_names=['Car','Car']", "names Car more than once"),
        ("model.class_names=['Car',' ']", "must be non-empty names"),
        ("model.class_names=['Car','car']", "names Car, car more than once"),  # cod-eval's rule
        ("runtime.find_unused_parameters='yes'", "auto, on or off"),
    ],
)
def test_bad_overrides_are_one_line_errors(override, message):
    with pytest.raises(ConfigError, match=message) as info:
        load_run_config("tiny", overrides=[override])
    assert "\n" not in str(info.value)


def test_bad_files_are_one_line_errors(tmp_path):
    bad_key = tmp_path / "bad.toml"
    bad_key.write_text("[optimization]\nlearning_rate = 1.0\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: unknown key 'optimization.learning_rate'"):
        load_run_config(bad_key)
    broken = tmp_path / "broken.toml"
    broken.write_text("[optimization\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_run_config(broken)
    with pytest.raises(ConfigError, match="no such config file"):
        load_run_config(tmp_path / "missing.toml")
    loop = tmp_path / "loop.toml"
    loop.write_text('base = "loop.toml"\n')
    with pytest.raises(
        ConfigError, match=r"loop\.toml: its bases form a cycle: loop\.toml -> loop"
    ):
        load_run_config(loop)


def test_resolved_config_round_trips_through_toml():
    config = load_run_config(
        "kitti", overrides=['data.options.scene_options={layout = "parking"}', "seed=3"]
    )
    assert tomllib.loads(dump_toml(config)) == config


def test_calibration_noise_specs():
    paper = parse_calibration_noise("paper", seed=4)
    assert paper.rotation_std == (0.01,) * 3 and paper.translation_std == (0.045,) * 3
    assert paper.seed == 4
    assert parse_calibration_noise("rot").translation_std == (0.0,) * 3
    assert parse_calibration_noise("trans").rotation_std == (0.0,) * 3
    custom = parse_calibration_noise("rot=0.02,trans=0.1")
    assert custom.rotation_std == (0.02,) * 3 and custom.translation_std == (0.1,) * 3
    assert parse_calibration_noise("none") is None and parse_calibration_noise(None) is None
    for bad in ("rot=x", "loud", "rot=-1", "rot=nan"):
        with pytest.raises(CodInputError, match="calibration noise"):
            parse_calibration_noise(bad)


def test_thread_pools_limit_numpy_blas():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    np.dot(np.ones((64, 64)), np.ones((64, 64)))  # BLAS loaded
    set_thread_pools(1)
    infos = [i for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    assert infos, "numpy's BLAS not found by threadpoolctl"
    assert all(i["num_threads"] == 1 for i in infos)


def test_the_unused_parameter_search_setting(run_config) -> None:
    """``runtime.find_unused_parameters``: auto is off for a built-in 3D detector alone (its
    parameters all get gradients, see the detectors' conformance test) and on for the fusion
    and plugins; a wrong word fails before any data work."""
    from cod_core.engine.distributed import unused_parameter_search
    from cod_core.engine.models import build_model

    lidar, fusion = build_model(run_config(kind="lidar")), build_model(run_config(kind="cod"))
    assert unused_parameter_search("auto", lidar) is False
    assert unused_parameter_search("auto", fusion) is True
    assert unused_parameter_search("auto", torch.nn.Linear(2, 2)) is True  # not ours: a plugin
    assert unused_parameter_search("on", lidar) is True
    assert unused_parameter_search("off", fusion) is False
    with pytest.raises(ConfigError, match="auto, on or off"):
        unused_parameter_search("true", lidar)


def test_a_relative_data_root_is_made_absolute_once(tmp_path, monkeypatch):
    """The config a checkpoint stores names the data folder as it was meant when it was loaded,
    not relative to wherever `cod predict` runs later."""
    (tmp_path / "work" / "data").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "work")
    config = load_run_config("tiny", overrides=["data.root='data'"])
    assert config["data"]["root"] == str(tmp_path / "work" / "data")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert load_run_config("tiny", overrides=["data.root='~/d'"])["data"]["root"] == str(
        tmp_path / "d"
    )
    assert load_run_config("tiny")["data"]["root"] == ""  # unset stays unset
