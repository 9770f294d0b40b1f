"""Overfit (slow): each detector's ``tiny`` preset on 8 frames reaches 3D AP (Car, moderate,
R40, IoU 0.5) >= 90 on those frames, or 90 % of what the devkit lets those frames score.

The devkit's R40 sampling caps AP at (true positives - 1) / 40 when there are fewer than 41
moderate cars: the toy frames carry 5-7 (all moderate) cars each, so AP >= 90 is reachable;
on 8 synthetic frames there are fewer moderate cars, and there the bar is 90 % of that ceiling.
The anchor-based detectors (PointPillars, SECOND) bound the ceiling by counting moderate cars,
the centre-based ones (PillarNet, CenterPoint) score the ground truth itself.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import torch

from cod_core.plugins import get_dataset, get_detector
from cod_core.testing import toy_frames

# cars crowded into the first 40 m (more moderate cars)
ANCHOR_SCENE = {"cars": (20, 30), "s_window": (4.0, 40.0)}
CENTRE_SCENE = {
    "cars": (20, 30),
    "van_fraction": 0.0,
    "parked_fraction": 0.5,
    "s_window": (0.0, 50.0),
    "pedestrians": (0, 1),
    "cyclists": (0, 0),
    "cross_prob": 0.8,
}


def toy_car_frames() -> list:
    return toy_frames(8, seed=1, class_names=("Car",), objects_per_frame=(5, 7))


def synthetic_frames(root, scene: dict) -> list:
    """8 frames of the synthetic generator, all in the train split, read back as KITTI."""
    synthetic = pytest.importorskip("cod_datasets.synthetic")
    synthetic.write_synthetic_dataset(
        out_dir=root, format="kitti", frames=8, seed=0, split={"train": 8}, **scene
    )
    return list(get_dataset("kitti").build(root, "train"))


def moderate_car_ceiling(frames: list) -> float:
    """``100 (n - 1) / 40`` (at most 100) for n KITTI moderate Car labels (2D height >= 25 px,
    occlusion <= 1, truncation <= 0.3)."""
    total = 0
    for f in frames:
        a = f.annotations.to_numpy()
        height = a.boxes2d[:, 3] - a.boxes2d[:, 1]
        names = np.array(a.names, dtype=str)
        total += int(
            ((names == "Car") & (height >= 25) & (a.occlusion <= 1) & (a.truncation <= 0.3)).sum()
        )
    return min(100.0, 100.0 * (total - 1) / 40.0)


def ground_truth_ap(frames: list) -> float:
    """Car 3D moderate R40 AP of the ground truth itself (distinct scores): the devkit ceiling."""
    from cod_detectors.overfit import frame_to_kitti
    from cod_eval.evaluate import KittiEvaluator

    evaluator = KittiEvaluator(classes=["Car"], metrics=["3d"], overlaps="loose")
    for i, frame in enumerate(frames):
        gt = frame_to_kitti(frame)
        scores = 1.0 - 1e-3 * (np.arange(len(gt.names)) + 100 * i)
        evaluator.process(gt, dataclasses.replace(gt, score=scores))
    return float(evaluator.evaluate().get("Car", "3d").r40[1])


def run_overfit(name: str, frames: list, steps: int) -> float:
    """Train ``name``'s tiny preset (Car only) ``steps`` steps on ``frames``; its AP on them."""
    from cod_detectors.overfit import kitti_ap, train_steps

    torch.manual_seed(0)
    model = get_detector(name).create("tiny", class_names=("Car",))
    start, cpu = time.perf_counter(), time.process_time()
    train_steps(model, frames, steps=steps, batch_size=2, lr=3e-3)
    ap = kitti_ap(model, frames)  # Car, 3D, moderate, R40, IoU 0.5
    print(
        f"{name} tiny: Car 3D moderate R40 AP {ap:.2f} in {time.perf_counter() - start:.0f} s"
        f" wall, {time.process_time() - cpu:.0f} s CPU"
    )
    return ap


@pytest.mark.slow
@pytest.mark.parametrize("source", ["toy", "synthetic"])
@pytest.mark.parametrize("name", ["pointpillars", "second"])
def test_anchor_detector_overfits_eight_frames(
    name: str, source: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    if source == "toy":
        frames = toy_car_frames()
    else:
        frames = synthetic_frames(tmp_path_factory.mktemp("synthetic"), ANCHOR_SCENE)
    ceiling = moderate_car_ceiling(frames)
    ap = run_overfit(name, frames, steps=150)
    print(f"{name} on {source} frames: ceiling {ceiling:.1f}")
    assert ap >= 0.9 * ceiling if ceiling < 100.0 else ap >= 90.0


@pytest.mark.slow
@pytest.mark.parametrize("source", ["toy", "synthetic"])
@pytest.mark.parametrize("name", ["pillarnet", "centerpoint"])
def test_centre_detector_overfits_eight_frames(
    name: str, source: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    if source == "toy":
        frames = toy_car_frames()
    else:
        frames = synthetic_frames(tmp_path_factory.mktemp("synthetic"), CENTRE_SCENE)
    ap = run_overfit(name, frames, steps=400)
    ceiling = ground_truth_ap(frames)
    print(f"{name} on {source} frames: ground truth scores {ceiling:.2f}")
    if source == "toy":
        assert ceiling == 100.0 and ap >= 90.0
    else:
        assert ap >= 0.9 * ceiling
