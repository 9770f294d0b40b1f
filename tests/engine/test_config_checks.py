"""Run-config checks: override values that look like TOML must be TOML, strings written back
exactly, learning-rate factors and the seed in range, dates refused, and errors of a base config
named against the file that holds them (with the closest known key)."""

from __future__ import annotations

import tomllib

import pytest

from cod_core.engine.config import ConfigError, dump_toml, load_run_config, override_text

ODD = 'odd/o\'brien "synth" back\\slash\tend'


def _one_line_error(*overrides: str, base="tiny") -> str:
    with pytest.raises(ConfigError) as info:
        load_run_config(base, overrides=list(overrides))
    assert "\n" not in str(info.value)
    return str(info.value)


def test_override_text_sets_a_string_as_it_is(tmp_path):
    root = tmp_path / ODD
    config = load_run_config("tiny", overrides=[override_text("data.root", str(root))])
    assert config["data"]["root"] == str(root)
    assert tomllib.loads(dump_toml(config)) == config
    for text in ("a\rb\x00c\x7f", "é ü ✓ 🚗", "\\u00e9", ""):
        set_ = load_run_config("tiny", overrides=[override_text("model.overrides.x", text)])
        assert set_["model"]["overrides"]["x"] == text
        assert tomllib.loads(dump_toml(set_)) == set_


@pytest.mark.parametrize(
    "value", ["'odd/o'brien synth'", '"a\\qb"', "[1, 2", "{a = 1", "'unclosed", '"x" y']
)
def test_a_value_that_starts_as_toml_but_does_not_parse_is_an_error(value):
    # was kept as the raw text, quotes and all: a data root of "'odd/o'brien synth'"
    message = _one_line_error(f"data.root={value}")
    assert message.startswith(f"--set data.root: {value!r} is not a valid TOML value (")


def test_plain_text_stays_a_string():
    config = load_run_config("tiny", overrides=["data.root=odd/o'brien", "model.overrides.x=a b"])
    assert config["data"]["root"].endswith("odd/o'brien")
    assert config["model"]["overrides"]["x"] == "a b"
    # text after a newline is not read as more keys: the whole text is the value
    assert _one_line_error("seed=1\nseed = 2").startswith("--set seed: seed must be an integer")


@pytest.mark.parametrize("key", ["min_lr_factor", "warmup_start_factor"])
@pytest.mark.parametrize("value", ["-0.5", "nan", "inf", "1.5"])
def test_learning_rate_factors_must_be_in_0_1(key, value):
    # a negative factor made the lr negative (gradient ascent); NaN a later "diverged" error
    message = _one_line_error(f"optimization.{key}={value}")
    assert message.startswith(f"optimization.{key} must be in [0, 1], got ")
    for good in ("0.0", "1.0"):
        assert load_run_config("tiny", overrides=[f"optimization.{key}={good}"])


@pytest.mark.parametrize("seed", ["99999999999999999999", "9223372036854775807", "4294967296",
                                  "-1"])  # fmt: skip
def test_the_seed_must_fit_the_generators(seed):
    # 2**63 - 1 was a traceback in the frame order ("Overflow when unpacking long long")
    assert _one_line_error(f"seed={seed}").startswith(
        f"seed must be in [0, 2**32 - 1 = {2**32 - 1}]"
    )
    assert load_run_config("tiny", overrides=[f"seed={2**32 - 1}"])["seed"] == 2**32 - 1


def test_lists_of_tables_are_written_and_dates_refused(tmp_path):
    # `--print-config` failed with "cannot write dict as TOML"
    config = load_run_config("tiny", overrides=['model.overrides.x=[{a = 1, "b c" = [{d = "e"}]}]'])
    assert config["model"]["overrides"]["x"] == [{"a": 1, "b c": [{"d": "e"}]}]
    assert tomllib.loads(dump_toml(config)) == config
    for value in ("1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "[{a = 1979-05-27}]"):
        message = _one_line_error(f"model.overrides.x={value}")
        assert message.startswith("--set model.overrides.x: model.overrides.x")
        assert "is a TOML date or time" in message
    (tmp_path / "dated.toml").write_text("[data.options]\nwhen = 2024-01-01\n")
    message = _one_line_error(base=tmp_path / "dated.toml")
    assert message.startswith(f"{tmp_path / 'dated.toml'}: data.options.when is a TOML date")
    assert _one_line_error("model.class_names=[1979-05-27]").endswith("(quote it)")


def test_an_error_in_a_base_names_the_base(tmp_path):
    folder = tmp_path / "cfg"
    folder.mkdir()
    (folder / "uk2.toml").write_text("[optimization]\nlearning_rate = 1.0\n")
    (folder / "child.toml").write_text('base = "uk2.toml"\nseed = 1\n')
    message = _one_line_error(base=folder / "child.toml")  # named the child before
    assert message.startswith(f"{folder / 'uk2.toml'}: unknown key 'optimization.learning_rate'")
    (folder / "uk2.toml").write_text("[optimization]\nepochs = 'ten'\n")
    assert _one_line_error(base=folder / "child.toml").startswith(
        f"{folder / 'uk2.toml'}: optimization.epochs must be an integer"
    )


def test_a_base_cycle_names_its_chain_and_a_deep_chain_its_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.toml").write_text('base = "sub/b.toml"\n')
    (tmp_path / "sub" / "b.toml").write_text('base = "../a.toml"\n')
    assert _one_line_error(base=tmp_path / "a.toml") == (
        f"{tmp_path / 'a.toml'}: its bases form a cycle: a.toml -> sub/b.toml -> a.toml"
    )
    for index in range(20):
        (tmp_path / f"deep{index}.toml").write_text(f'base = "deep{index + 1}.toml"\n')
    (tmp_path / "deep20.toml").write_text("")
    message = _one_line_error(base=tmp_path / "deep0.toml")
    assert message == (f"{tmp_path / 'deep0.toml'}: more than 16 nested bases (the next: "
                       f"{tmp_path / 'deep16.toml'})")  # fmt: skip


@pytest.mark.parametrize(
    ("override", "unknown", "hint"),
    [("optimization.lrr=1", "optimization.lrr", "did you mean 'optimization.lr'? "),
     ("optimisation.lr=1", "optimisation", "did you mean 'optimization'? "),
     ("lr=1", "lr", "did you mean 'optimization.lr'? "),
     ("runtime.worker=1", "runtime.worker", "did you mean 'runtime.num_workers'? "),
     ("optimization.learning_rate=1", "optimization.learning_rate", "")],
)  # fmt: skip
def test_an_unknown_key_says_the_closest_known_one(override, unknown, hint):
    key = override.split("=")[0]
    message = _one_line_error(override)
    assert message.startswith(f"--set {key}: unknown key {unknown!r} ({hint}known here: ")
