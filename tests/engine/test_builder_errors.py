"""A model builder that fails (a plugin's, or a built-in given a bad override) is one line that
names the model and the plugin, not a traceback (a tester's report)."""

from __future__ import annotations

import pytest

from cod_core.engine import load_run_config
from cod_core.engine.config import ConfigError
from cod_core.engine.models import build_model
from cod_core.plugins import DetectorSpec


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
