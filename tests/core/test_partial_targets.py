"""A batch where some frames are unlabelled: ``collate`` keeps per-sample targets (None for the
unlabelled frame) and no model silently returns no losses for it: every learned detector and
RT-DETR's target builder raise, naming the unlabelled frame."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from cod_core.plugins import list_detectors
from cod_core.rtdetr.batch_adapter import rtdetr_targets
from cod_core.structures import collate
from cod_core.toy_data import toy_frames


def _frames_with_one_unlabelled(n: int = 3, **options) -> list:
    frames = toy_frames(n, seed=5, **options)
    frames[1] = dataclasses.replace(frames[1], annotations=None)
    return frames


def test_collate_keeps_the_targets_of_labelled_frames() -> None:
    frames = _frames_with_one_unlabelled()
    batch = collate(frames, image_size=None)
    assert batch.targets is not None and batch.targets[1] is None
    for index in (0, 2):
        torch.testing.assert_close(
            batch.targets[index].boxes3d,
            torch.as_tensor(frames[index].annotations.boxes3d, dtype=torch.float32),
        )
    assert batch.unlabelled_frames() == [frames[1].frame_id]
    moved = batch.to("cpu")
    assert moved.targets[1] is None and moved.targets[0].labels.dtype == torch.int64


def test_complete_targets_all_none_or_an_error() -> None:
    labelled = collate(toy_frames(2, seed=6), image_size=None)
    assert len(labelled.complete_targets("test")) == 2
    unlabelled = [dataclasses.replace(f, annotations=None) for f in toy_frames(2, seed=6)]
    batch = collate(unlabelled, image_size=None)
    assert batch.targets is None and batch.complete_targets("test") is None
    mixed = collate(_frames_with_one_unlabelled(), image_size=None)
    with pytest.raises(ValueError, match=r"^the-model: frames 000001 have no labels"):
        mixed.complete_targets("the-model")


def _learned_detectors() -> list[str]:
    return [spec.name for spec in list_detectors() if spec.plugin == "cod-detectors"]


@pytest.mark.parametrize("name", _learned_detectors())
@pytest.mark.parametrize("training", [True, False])
def test_detector_refuses_a_partly_labelled_batch(name: str, training: bool) -> None:
    spec = {s.name: s for s in list_detectors()}[name]
    torch.manual_seed(0)
    model = spec.create("tiny").train(training)
    frames = _frames_with_one_unlabelled()
    with torch.no_grad():
        assert model(collate([frames[0], frames[2]], image_size=None)).losses  # learned: losses
        with pytest.raises(ValueError, match=f"frames {frames[1].frame_id} have no labels"):
            model(collate(frames, image_size=None))
        unlabelled = [dataclasses.replace(f, annotations=None) for f in frames]
        output = model(collate(unlabelled, image_size=None))  # prediction: no losses, no error
    assert output.losses == {} and len(output.detections) == 3


def test_rtdetr_targets_refuse_a_partly_labelled_batch() -> None:
    frames = _frames_with_one_unlabelled(with_images=True)
    assert len(rtdetr_targets(collate([frames[0], frames[2]], image_size=(192, 640)))) == 2
    with pytest.raises(ValueError, match="rtdetr_targets: frames 000001 have no labels"):
        rtdetr_targets(collate(frames, image_size=(192, 640)))
