"""A model or dataset builder that fails (a plugin's, or a built-in given a bad override) is one
line that names the model or dataset and the plugin, not a traceback (a tester's report)."""

from __future__ import annotations

import pytest

from cod_core.engine import load_run_config
from cod_core.engine.config import ConfigError
from cod_core.engine.data import build_dataset
from cod_core.engine.models import build_model
from cod_core.errors import CodInputError
from cod_core.plugins import DatasetSpec, DetectorSpec


def _config(*overrides: str) -> dict:
    return load_run_config("tiny", overrides=["model.kind=lidar", *overrides])


def test_a_plugin_builder_that_raises_is_one_line_naming_the_plugin(cod_plugin):
    def build(preset, class_names, **overrides):
        raise RuntimeError("CUDA kernels missing")

    class Boom:
        @staticmethod
        def cod_register_detectors(register):
            register(DetectorSpec(name="boom", description="", presets={"tiny": {}}, build=build))

    cod_plugin(Boom, name="boom-plugin")
    with pytest.raises(ConfigError) as err:
        build_model(_config("model.detector='boom'"))
    text = str(err.value)
    assert "\n" not in text
    # a plugin registered in-process (a test's) is named so; an installed one by its distribution
    assert (
        "model (lidar 'boom' 'tiny', plugin (in-process)): building it failed: RuntimeError: "
        in (text)
    )
    assert "CUDA kernels missing" in text


@pytest.mark.parametrize(
    ("voxel_size", "error"),
    [("[0.0, 0.0, 0.0]", "ZeroDivisionError"), ("[0.2, 0.2]", "IndexError"),
     ("[-0.2, 0.2, 4.0]", "RuntimeError")],
)  # fmt: skip
def test_a_bad_override_of_a_built_in_is_one_line(voxel_size, error):
    with pytest.raises(ConfigError) as err:
        build_model(_config(f"model.overrides.voxel_size={voxel_size}"))
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"model (lidar 'pointpillars' 'tiny'): building it failed: {error}: ")


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda root, split, **options: 1 / 0, "failed to open split 'train': ZeroDivisionError: "),
        (lambda root, split, **options: 7, "built a int, not a sequence of frames"),
    ],
)
def test_a_plugin_dataset_that_fails_or_builds_no_frames_is_one_line(
    cod_plugin, tmp_path, build, message
):
    class Broken:
        @staticmethod
        def cod_register_datasets(register):
            register(DatasetSpec(name="broken", description="", build=build))

    cod_plugin(Broken, name="broken-plugin")
    config = _config("data.dataset='broken'", f"data.root='{tmp_path}'")
    with pytest.raises(CodInputError) as err:
        build_dataset(config, "train", train=True)
    text = str(err.value)
    assert "\n" not in text and str(tmp_path) in text
    assert "dataset 'broken' (plugin (in-process)) " in text and message in text


def test_cod_debug_keeps_a_builders_traceback(monkeypatch):
    """A bug in a builder is no input error: COD_DEBUG=1 lets the original exception through."""
    monkeypatch.setenv("COD_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        build_model(_config("model.overrides.voxel_size=[0.0, 0.0, 0.0]"))
