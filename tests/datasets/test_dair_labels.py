"""DAIR-V2X-I label files with values of the wrong JSON type or out of range: one line naming
the file, the object and the key, what was expected and what was found (never Python's
TypeError text, never a value accepted silently). Each case edits a copy of a synthetic set."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from cod_core.errors import CodInputError
from cod_datasets.dair import DairV2XIDataset


def _label(root: Path) -> Path:
    return root / "label" / "virtuallidar" / "000000.json"


def _edit_objects(path: Path, edit: Callable[[list[Any]], None]) -> None:
    objects = json.loads(path.read_text())
    edit(objects)
    path.write_text(json.dumps(objects))


def _set(key: str, value: Any) -> Callable[[list[Any]], None]:
    """Set ``key`` (``3d_dimensions.l`` for a nested one) of the first object to ``value``."""

    def edit(objects: list[Any]) -> None:
        section, _, field = key.partition(".")
        if field:
            objects[0][section][field] = value
        else:
            objects[0][key] = value

    return edit


def _replace_first(value: Any) -> Callable[[list[Any]], None]:
    def edit(objects: list[Any]) -> None:
        objects[0] = value

    return edit


def _load_error(root: Path) -> str:
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(root, "train").load("000000")
    text = str(exc.value)
    assert "\n" not in text, text
    assert text.startswith(f"{_label(root)}: "), text
    return text.removeprefix(f"{_label(root)}: ")


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("3d_dimensions.l", -1.8, "object 0: negative box size (l=-1.8, w="),
        ("3d_dimensions.h", "-0.5", "negative box size ("),
        ("3d_dimensions.w", -1, "; 3d_dimensions must be >= 0"),
    ],
)
def test_negative_box_size_is_an_error_as_for_kitti(dair_copy, key, value, message):
    _edit_objects(_label(dair_copy), _set(key, value))
    assert message in _load_error(dair_copy)


def test_zero_box_size_is_accepted_as_for_kitti(dair_copy):
    _edit_objects(_label(dair_copy), _set("3d_dimensions.h", 0))
    frame = DairV2XIDataset(dair_copy, "train").load("000000")
    assert frame.annotations.boxes3d[0, 5] == 0


@pytest.mark.parametrize(
    "edit,message",
    [
        (
            _set("3d_location", None),
            "object 0: 3d_location is null, expected an object with keys x, y, z",
        ),
        (_set("3d_location", [1, 2, 3]), "object 0: 3d_location is a list, expected an object"),
        (_set("3d_dimensions", "1 2 3"), "object 0: 3d_dimensions is a string ('1 2 3'), expected"),
        (
            _set("2d_box", [0, 0, 1, 1]),
            "object 0: 2d_box is a list, expected an object with keys xmin",
        ),
        (_replace_first("Car"), "object 0 is a string ('Car'), expected an object"),
        (_replace_first(None), "object 0 is null, expected an object"),
        (_replace_first([1, 2]), "object 0 is a list, expected an object"),
        (_set("type", 3), "object 0: type is a number (3), expected a string"),
        (_set("type", None), "object 0: type is null, expected a string"),
        (_set("rotation", True), "object 0: rotation is a boolean (true), not a number"),
        (_set("rotation", None), "object 0: rotation is null, not a number"),
        (_set("3d_location.x", {"v": 1}), "object 0: 3d_location.x is an object, not a number"),
        (_set("rotation", 10**400), "object 0: rotation is too large for float32"),
        (lambda objects: objects[0]["2d_box"].pop("ymax"), "object 0: 2d_box lacks key 'ymax'"),
        (lambda objects: objects[0].pop("rotation"), "object 0 lacks key 'rotation'"),
        # float() reads "1_5" as 15: a 15 m box without a word
        (_set("3d_dimensions.h", "1_5"), "object 0: 3d_dimensions.h is a string ('1_5'), not a"),
    ],
    ids=[
        "location-null",
        "location-list",
        "dimensions-string",
        "box2d-list",
        "object-string",
        "object-null",
        "object-list",
        "type-number",
        "type-null",
        "rotation-bool",
        "rotation-null",
        "coordinate-object",
        "rotation-huge-int",
        "box2d-partial",
        "no-rotation",
        "underscore-number",
    ],
)
def test_wrong_json_type_names_object_key_and_types(dair_copy, edit, message):
    _edit_objects(_label(dair_copy), edit)
    text = _load_error(dair_copy)
    assert message in text, text
    assert "subscriptable" not in text and "indices must be" not in text, text


@pytest.mark.parametrize("key", ["occluded_state", "truncated_state"])
@pytest.mark.parametrize(
    "value,found",
    [
        (7, "a number (7)"),
        (-1, "a number (-1)"),
        (3, "a number (3)"),
        ("1.5", "a string ('1.5')"),
        (0.5, "a number (0.5)"),
        (True, "a boolean (true)"),
        (None, "null"),
        ("0_1", "a string ('0_1')"),
    ],
)
def test_state_outside_0_1_2_is_an_error(dair_copy, key, value, found):
    _edit_objects(_label(dair_copy), _set(key, value))
    assert f"object 0: {key} is {found}, expected 0, 1 or 2" in _load_error(dair_copy)


@pytest.mark.parametrize("value,level", [("2", 2), (2, 2), (1.0, 1), ("0", 0)])
def test_states_0_1_2_as_numbers_or_strings_are_read(dair_copy, value, level):
    _edit_objects(_label(dair_copy), _set("occluded_state", value))
    _edit_objects(_label(dair_copy), _set("truncated_state", value))
    ann = DairV2XIDataset(dair_copy, "train").load("000000").annotations
    assert ann.occlusion[0] == level
    assert ann.truncation[0] == min(level, 1)
