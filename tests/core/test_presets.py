"""cod_core.presets: TOML presets with ``base`` inheritance and strict overrides."""

from __future__ import annotations

import pytest

from cod_core.presets import (
    PresetError,
    UnknownPresetError,
    load_presets,
    record_preset,
    resolve_preset,
)

FAMILY = """
[big]
width = 256
sizes = [1, 2, 3]
head = { conv = 2, loss = { cls = 1.0, loc = 2.0 } }
anchors = { Car = { size = [3.9, 1.6, 1.56] } }

[small]
base = "big"
width = 32
sizes = [4]
head = { loss = { loc = 0.5 } }
dropout = 0.1

[smaller]
base = "small"
width = 8
"""


def test_base_inherits_and_merges_tables_key_by_key() -> None:
    presets = load_presets(FAMILY)
    assert presets["big"]["width"] == 256 and "dropout" not in presets["big"]
    small = presets["small"]
    assert "base" not in small
    assert small["width"] == 32 and small["sizes"] == [4]  # scalars and lists replace
    assert small["head"] == {"conv": 2, "loss": {"cls": 1.0, "loc": 0.5}}  # tables merge
    assert small["anchors"] == presets["big"]["anchors"]
    smaller = presets["smaller"]  # a chain of bases
    assert smaller["width"] == 8 and smaller["dropout"] == 0.1 and smaller["head"]["conv"] == 2
    # resolving one preset never changes another
    smaller["head"]["conv"] = 99
    assert load_presets(FAMILY)["small"]["head"]["conv"] == 2


def test_load_from_a_path_names_the_file_in_errors(tmp_path) -> None:
    path = tmp_path / "family.toml"
    path.write_text(FAMILY, encoding="utf-8")
    assert load_presets(path) == load_presets(FAMILY)
    assert load_presets(str(path)) == load_presets(FAMILY)
    path.write_text("[a]\nx = \n", encoding="utf-8")
    with pytest.raises(PresetError, match=r"family\.toml: not valid TOML"):
        load_presets(path)
    with pytest.raises(PresetError, match=r"missing\.toml: cannot read presets"):
        load_presets(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[a]\nbase = "zzz"\n', "preset 'a' has base 'zzz', which is not a preset"),
        ('[a]\nbase = "b"\n[b]\nbase = "a"\n', "preset bases loop: a -> b -> a"),
        ('[a]\nbase = "a"\n', "preset bases loop: a -> a"),
        ("x = 1\n", "'x' must be a preset table"),
        ("[a]\nbase = 3\n", "base must name a preset"),
    ],
)
def test_bad_files_are_one_line_errors(text: str, message: str) -> None:
    with pytest.raises(PresetError, match="^my.toml: .*" + message.replace("(", r"\(")) as err:
        load_presets(text, label="my.toml")
    assert "\n" not in str(err.value)


def test_resolve_merges_overrides() -> None:
    presets = load_presets(FAMILY)
    config = resolve_preset(presets, "small", {"width": 64, "head": {"loss": {"cls": 3.0}}})
    assert config["width"] == 64 and config["head"]["loss"] == {"cls": 3.0, "loc": 0.5}
    assert presets["small"]["width"] == 32  # the presets are not changed
    # an option another preset of the family sets is known
    assert resolve_preset(presets, "big", {"dropout": 0.2})["dropout"] == 0.2


def test_resolve_is_strict_about_names_and_options() -> None:
    presets = load_presets(FAMILY)
    with pytest.raises(UnknownPresetError, match=r"^fam: no preset 'huge'; known presets: big"):
        resolve_preset(presets, "huge", {}, label="fam")
    with pytest.raises(KeyError):  # a missing name is a KeyError too
        resolve_preset(presets, "huge", {}, label="fam")
    with pytest.raises(PresetError, match=r"fam preset 'small': unknown option 'widht'"):
        resolve_preset(presets, "small", {"widht": 3}, label="fam")
    with pytest.raises(
        PresetError, match=r"unknown option 'head\.loss\.dir'; known here: cls, loc"
    ):
        resolve_preset(presets, "small", {"head": {"loss": {"dir": 0.2}}})
    with pytest.raises(PresetError, match=r"option 'head' is a table"):
        resolve_preset(presets, "small", {"head": 3})
    with pytest.raises(PresetError, match=r"option 'width' is not a table"):
        resolve_preset(presets, "small", {"width": {"a": 1}})


def test_open_tables_take_new_keys() -> None:
    presets = load_presets(FAMILY)
    with pytest.raises(PresetError, match=r"unknown option 'anchors\.Van'"):
        resolve_preset(presets, "big", {"anchors": {"Van": {"size": [5.0, 2.0, 2.0]}}})
    config = resolve_preset(
        presets,
        "big",
        {"anchors": {"Van": {"size": [5.0, 2.0, 2.0]}, "Car": {"extra": 1}}},
        open_tables=("anchors",),
    )
    assert config["anchors"]["Van"] == {"size": [5.0, 2.0, 2.0]}
    assert config["anchors"]["Car"] == {"size": [3.9, 1.6, 1.56], "extra": 1}


def test_record_preset_stamps_a_copy() -> None:
    class Model:
        pass

    config = {"width": 3, "head": {"conv": 1}}
    model = record_preset(Model(), name="fam", preset="small", config=config)
    config["head"]["conv"] = 2
    assert (model.name, model.preset, model.config) == (
        "fam",
        "small",
        {"width": 3, "head": {"conv": 1}},
    )
