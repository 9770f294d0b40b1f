"""Overfit (slow): ``tiny`` COD on 8 synthetic car-park frames reaches 2D Bbox AP (Car,
moderate, R40, IoU 0.7) >= 90 through the LiDAR-query outputs; with the paper's calibration
noise at test time (rotation std 0.01 rad, translation std 0.045 m per axis, a draw the
training never saw) its AP stays within 10 points of the noise-free value while the
projection baseline (the same 3D detector) drops by more than 10.

Training draws a fresh paper-noise calibration per sample and step (the fusion's training-time
noise, issue 9 item 6), so the decoder learns to correct a misalignment rather than one fixed
offset per frame.
"""

from __future__ import annotations

import pytest
import torch

from cod_core.fusion import build_consistency_detector

from .overfit_support import (
    FULL_R40,
    Timer,
    bbox_ap,
    moderate_cars,
    paper_noise,
    predict,
    projection_results,
    synthetic_parking_frames,
    train_cod,
    with_noise,
)

CLASSES = ("Car",)
TRAIN_NOISE_SEED, TEST_NOISE_SEED = 100, 7


@pytest.fixture(scope="module")
def parking_frames(tmp_path_factory: pytest.TempPathFactory) -> list:
    pytest.importorskip("cod_datasets.synthetic")
    frames = synthetic_parking_frames(tmp_path_factory.mktemp("parking"))
    n = moderate_cars(frames)
    assert len(frames) == 8 and n >= FULL_R40, n
    return frames


@pytest.mark.slow
@pytest.mark.parametrize(
    ("detector", "steps"), [("pointpillars", 300), ("centerpoint", 300)], ids=["anchor", "centre"]
)
def test_tiny_cod_overfits_and_absorbs_calibration_noise(
    parking_frames: list, detector: str, steps: int
) -> None:
    torch.manual_seed(0)
    model = build_consistency_detector(detector=detector, preset="tiny", class_names=CLASSES)
    timer = Timer()
    train_cod(model, parking_frames, steps=steps, noise=paper_noise(TRAIN_NOISE_SEED))
    noisy_frames = with_noise(parking_frames, paper_noise(TEST_NOISE_SEED))
    cod_clean = bbox_ap(predict(model, parking_frames), parking_frames, CLASSES)
    cod_noisy = bbox_ap(predict(model, noisy_frames), parking_frames, CLASSES)
    proj_clean = bbox_ap(projection_results(model, parking_frames), parking_frames, CLASSES)
    proj_noisy = bbox_ap(projection_results(model, noisy_frames), parking_frames, CLASSES)
    print(
        f"{model.name} {steps} steps ({timer}): 2D AP R40 moderate IoU 0.7 — COD {cod_clean:.1f} "
        f"clean / {cod_noisy:.1f} noisy; projection {proj_clean:.1f} / {proj_noisy:.1f}"
    )
    assert cod_clean >= 90.0
    assert cod_clean - cod_noisy <= 10.0
    assert proj_clean - proj_noisy > 10.0
