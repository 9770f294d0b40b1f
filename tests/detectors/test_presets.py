"""Every detector (and RT-DETR) through the one preset loader: strict overrides, inheritance,
and the name / preset / resolved config each built model records."""

from __future__ import annotations

import pytest

from cod_core.plugins import get_detector
from cod_core.presets import PresetError, resolve_preset
from cod_core.rtdetr import build_rtdetr, resolve_config

DETECTORS = ["pointpillars", "second", "centerpoint", "pillarnet"]
CLASS_NAMES = ("Car", "Pedestrian", "Cyclist")


@pytest.mark.parametrize("name", DETECTORS)
def test_unknown_override_is_rejected(name: str) -> None:
    # PointPillars and SECOND used to build with this typo and ignore it
    with pytest.raises(
        PresetError, match=rf"^{name} preset 'tiny': unknown option 'max_voxel_train'"
    ):
        get_detector(name).create("tiny", CLASS_NAMES, max_voxel_train=5)
    with pytest.raises(ValueError, match=r"unknown option 'head\.no_such_weight'"):
        get_detector(name).create("tiny", CLASS_NAMES, head={"no_such_weight": 1.0})


@pytest.mark.parametrize("name", DETECTORS)
def test_built_model_records_name_preset_and_resolved_config(name: str) -> None:
    spec = get_detector(name)
    model = spec.create("tiny", CLASS_NAMES)
    assert (model.name, model.preset) == (name, "tiny")
    assert model.config == dict(spec.presets["tiny"])
    assert "base" not in model.config


def test_recorded_config_holds_the_overrides() -> None:
    model = get_detector("pointpillars").create(
        "tiny", CLASS_NAMES, max_voxels_train=500, head={"nms_thresh": 0.2}
    )
    assert model.config["max_voxels_train"] == 500 and model.max_voxels[True] == 500
    assert model.config["head"]["nms_thresh"] == 0.2
    assert model.config["head"]["cls_weight"] == 1.0  # the rest of the table is kept
    model = get_detector("centerpoint").create("tiny", CLASS_NAMES, decode={"score_threshold": 0.3})
    assert model.config["decode"]["score_threshold"] == 0.3
    assert model.head.decode_config.score_threshold == 0.3


@pytest.mark.parametrize("name", ["pointpillars", "second"])
def test_anchor_tables_take_new_classes(name: str) -> None:
    van = {"sizes": [[5.0, 2.0, 2.0]], "rotations": [0.0, 1.57], "bottom_heights": [-1.7]}
    van |= {"matched_threshold": 0.6, "unmatched_threshold": 0.45}
    model = get_detector(name).create("tiny", ("Car", "Van"), head={"anchors": {"Van": van}})
    assert model.config["head"]["anchors"]["Van"] == van
    assert model.head.num_anchors_per_location == 4


@pytest.mark.parametrize("name", ["pointpillars", "second", "centerpoint"])
def test_tiny_inherits_what_it_shares_with_kitti(name: str) -> None:
    presets = get_detector(name).presets
    kitti, tiny = presets["kitti"], presets["tiny"]
    assert tiny["head"]["cls_weight"] == kitti["head"]["cls_weight"]
    if "anchors" in kitti["head"]:
        assert tiny["head"]["anchors"] == kitti["head"]["anchors"]
    # and resolving a preset leaves the registered tables as they are
    resolve_preset(presets, "tiny", {"head": {"cls_weight": 5.0}}, label=name)
    assert presets["tiny"]["head"]["cls_weight"] == kitti["head"]["cls_weight"]


def test_rtdetr_records_and_inherits() -> None:
    model = build_rtdetr("tiny", num_classes=3, num_queries=20)
    assert (model.name, model.preset, model.variant) == ("rtdetr", "tiny", "tiny")
    assert model.config == resolve_config("tiny", num_queries=20)
    assert model.config["decoder"]["num_queries"] == 20
    r18, kitti = resolve_config("r18"), resolve_config("kitti")
    assert kitti["input_size"] == [192, 640] and {**kitti, "input_size": r18["input_size"]} == r18
    assert resolve_config("r34")["encoder"] == r18["encoder"]
    with pytest.raises(PresetError, match=r"unknown option 'decoder\.num_querys'"):
        resolve_config("tiny", decoder={"num_querys": 3})
    with pytest.raises(PresetError, match="no preset 'r19'"):
        build_rtdetr("r19")
