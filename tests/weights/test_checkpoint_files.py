"""Reading upstream checkpoint files: real files round-trip; bad ones are one line naming the
file."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from cod_core.plugins import get_detector
from cod_core.rtdetr import build_rtdetr
from cod_core.weights import WeightsError, load_upstream_weights

KITTI_CLASSES = ("Car", "Pedestrian", "Cyclist")


class _TrainingArguments:
    """An arbitrary object, as some checkpoints pickle beside the weights."""


@pytest.fixture(scope="module")
def pointpillars() -> torch.nn.Module:
    return get_detector("pointpillars").build("kitti", class_names=KITTI_CLASSES)


def _error(model: torch.nn.Module, what, **options) -> str:
    with pytest.raises(WeightsError) as info:
        load_upstream_weights(model, what, **options)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_openpcdet_checkpoint_file_round_trip(tmp_path: Path, random_upstream_state) -> None:
    upstream = random_upstream_state("openpcdet_pointpillar_kitti")
    path = tmp_path / "pointpillar_7728.pth"
    # OpenPCDet's checkpoint layout (tools/train_utils: epoch, it, model_state, optimizer_state)
    torch.save({"epoch": 80, "it": 0, "model_state": upstream, "optimizer_state": {}}, path)
    model = get_detector("pointpillars").build("kitti", class_names=KITTI_CLASSES)
    report = load_upstream_weights(model, path)
    assert report.complete and report.source == "openpcdet" and report.path == str(path)
    torch.testing.assert_close(
        model.state_dict()["head.conv_dir_cls.weight"], upstream["dense_head.conv_dir_cls.weight"]
    )
    assert str(path) in report.summary()


def test_corrupt_and_truncated_files(tmp_path: Path, pointpillars, random_upstream_state) -> None:
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"\x00not a checkpoint\xff" * 64)
    message = _error(pointpillars, garbage)
    assert message.startswith(f"{garbage}: not a readable torch checkpoint")
    whole = tmp_path / "whole.pth"
    torch.save({"model_state": random_upstream_state("openpcdet_pointpillar_kitti")}, whole)
    truncated = tmp_path / "truncated.pth"
    truncated.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    assert _error(pointpillars, truncated).startswith(f"{truncated}: not a readable")
    empty = tmp_path / "empty.pth"
    empty.write_bytes(b"")
    assert _error(pointpillars, empty).startswith(f"{empty}: not a readable")


def test_missing_file_directory_and_foreign_content(tmp_path: Path, pointpillars) -> None:
    assert (
        _error(pointpillars, tmp_path / "nope.pth")
        == f"{tmp_path / 'nope.pth'}: weights file not found"
    )
    assert "not a regular file" in _error(pointpillars, tmp_path)
    listed = tmp_path / "list.pth"
    torch.save([torch.zeros(1)], listed)
    assert _error(pointpillars, listed) == f"{listed}: holds a list, not a checkpoint dict"
    no_weights = tmp_path / "meta.pth"
    torch.save({"epoch": 3, "note": "x"}, no_weights)
    assert "no weights found" in _error(pointpillars, no_weights)
    ours = tmp_path / "last.pt"
    torch.save({"format": "cod-checkpoint", "model": {}}, ours)
    assert "a COD checkpoint" in _error(pointpillars, ours)
    empty_entry = tmp_path / "empty_entry.pth"
    torch.save({"model_state": {}}, empty_entry)
    assert _error(pointpillars, empty_entry) == f"{empty_entry}: no tensors under [model_state]"
    not_tensor = tmp_path / "bad_entry.pth"
    torch.save({"model_state": {"vfe.pfn_layers.0.linear.weight": [1.0, 2.0]}}, not_tensor)
    assert "is a list, not a tensor" in _error(pointpillars, not_tensor)


def test_weights_for_the_wrong_model_or_source(pointpillars, random_upstream_state) -> None:
    openpcdet = {"model_state": random_upstream_state("openpcdet_pointpillar_kitti")}
    rtdetr_state = {"model": random_upstream_state("rtdetr_presnet18vd_backbone_pretrained")}
    assert "openpcdet weights (model_state), not rtdetr" in _error(
        pointpillars, openpcdet, source="rtdetr"
    )
    assert "has no RT-DETR" in _error(pointpillars, rtdetr_state)
    assert "has no OpenPCDet key map" in _error(build_rtdetr("tiny", num_classes=3), openpcdet)
    assert "unknown weights source" in _error(pointpillars, openpcdet, source="mmdet")
    assert "unknown spconv_layout" in _error(
        get_detector("second").build("kitti", class_names=KITTI_CLASSES),
        {"model_state": random_upstream_state("openpcdet_second_kitti")},
        spconv_layout="spconv3",
    )
    anonymous = {"weight": torch.zeros(2)}  # a bare state dict of neither naming
    assert "cannot tell whether these are RT-DETR or OpenPCDet weights" in _error(
        pointpillars, anonymous
    )


def test_checkpoint_with_pickled_objects_is_refused_in_one_line(
    tmp_path: Path, pointpillars
) -> None:
    path = tmp_path / "with_args.pth"
    torch.save({"model_state": {"w": torch.zeros(1)}, "args": _TrainingArguments()}, path)
    message = _error(pointpillars, path)
    assert message.startswith(f"{path}: holds objects that torch.load(weights_only=True) refuses")
    assert "_TrainingArguments" in message
