"""Overfit (slow): each detector's ``tiny`` preset on 8 frames reaches 3D AP (Car, moderate,
R40, IoU 0.5) >= 90 on those frames.

The devkit's R40 sampling caps AP at 100 (n - 1) / 40 for n < 41 moderate cars, so the frames
must hold at least 41: the toy frames carry 5-7 (all moderate) cars each, and the synthetic
frames are the generator's car-dense ``layout="parking"`` scenes (cars parked in bays where
the sensor sees most of each); both cases check the count before training.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from cod_core.plugins import get_dataset, get_detector
from cod_core.testing import toy_frames
from cod_eval.kitti_classes import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT

#: 8 dense car-park frames (about 9 moderate cars each)
PARKING_SCENE = {"layout": "parking", "cars": (30, 30), "van_fraction": 0.0}
MODERATE = 1  # index into cod_eval's difficulty tables
#: fewest moderate cars for which R40 AP can reach 100
FULL_R40 = 41


def toy_car_frames(ground_points: int = 3000) -> list:
    return toy_frames(
        8, seed=1, class_names=("Car",), objects_per_frame=(5, 7), ground_points=ground_points
    )


def synthetic_frames(root) -> list:
    """8 dense car-park frames of the synthetic generator, all in the train split, read back
    as KITTI."""
    synthetic = pytest.importorskip("cod_datasets.synthetic")
    synthetic.write_synthetic_dataset(
        out_dir=root, format="kitti", frames=8, seed=0, split={"train": 8}, **PARKING_SCENE
    )
    return list(get_dataset("kitti").build(root, "train"))


def moderate_cars(frames: list) -> int:
    """Car labels the devkit counts at moderate difficulty (``cleanData``: 2D height > 25 px,
    occlusion <= 1, truncation <= 0.3)."""
    total = 0
    for f in frames:
        a = f.annotations.to_numpy()
        height = a.boxes2d[:, 3] - a.boxes2d[:, 1]
        names = np.array(a.names, dtype=str)
        total += int(
            (
                (names == "Car")
                & (height > MIN_HEIGHT[MODERATE])
                & (a.occlusion <= MAX_OCCLUSION[MODERATE])
                & (a.truncation <= MAX_TRUNCATION[MODERATE])
            ).sum()
        )
    return total


def eight_frames(source: str, tmp_path_factory: pytest.TempPathFactory) -> list:
    """The toy or synthetic frames, checked to hold enough moderate cars for AP 100.

    ``toy-sparse-ground``: the toy frames with 300 instead of 3000 scattered ground points, for
    the learning gate's sparse-convolution detector. Each scattered point is a pillar of its
    own, which a strided sparse convolution grows into nine: with 3000 of them the PillarNet
    gate took 583 s alone on the 2.0 GHz CI core, with 300 it reaches AP 100 in 300 steps in
    about a third of that (measured beside another training).
    """
    if source.startswith("toy"):
        frames = toy_car_frames(300 if source == "toy-sparse-ground" else 3000)
    else:
        frames = synthetic_frames(tmp_path_factory.mktemp("synthetic"))
    n = moderate_cars(frames)
    print(f"{source} frames: {n} moderate cars")
    assert len(frames) == 8 and n >= FULL_R40, n
    return frames


def run_overfit(
    name: str, frames: list, steps: int, autocast_dtype: torch.dtype | None = None
) -> float:
    """Train ``name``'s tiny preset (Car only) ``steps`` steps on ``frames`` (under CPU
    autocast with ``autocast_dtype``); its AP on them (evaluated in float32)."""
    from cod_core.engine.short_training import kitti_ap, train_steps

    torch.manual_seed(0)
    model = get_detector(name).create("tiny", class_names=("Car",))
    start, cpu = time.perf_counter(), time.process_time()
    train_steps(model, frames, steps=steps, batch_size=2, lr=3e-3, autocast_dtype=autocast_dtype)
    ap = kitti_ap(model, frames)  # Car, 3D, moderate, R40, IoU 0.5
    print(
        f"{name} tiny{'' if autocast_dtype is None else f' ({autocast_dtype})'}:"
        f" Car 3D moderate R40 AP {ap:.2f} in {time.perf_counter() - start:.0f} s"
        f" wall, {time.process_time() - cpu:.0f} s CPU"
    )
    return ap


#: CI's learning gate (``nox -s tests`` runs it with the fast suite): the cheapest honest overfit
#: test of each kind, one anchor detector and one centre detector. Its step counts are the
#: fewest that reached AP 100 (not just the 90 asserted) on these frames here: PointPillars 80
#: (100 at 80 and at 100 steps), PillarNet 300 (97.3 at 250, 100 at 300)
_GATE = pytest.mark.learning_gate


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "source", "steps"),
    [
        pytest.param("pointpillars", "toy", 80, marks=_GATE),
        ("pointpillars", "synthetic", 150),
        ("second", "toy", 150),
        ("second", "synthetic", 150),
    ],
)
def test_anchor_detector_overfits_eight_frames(
    name: str, source: str, steps: int, tmp_path_factory: pytest.TempPathFactory
) -> None:
    frames = eight_frames(source, tmp_path_factory)
    assert run_overfit(name, frames, steps=steps) >= 90.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "source", "steps"),
    [
        pytest.param("pillarnet", "toy-sparse-ground", 300, marks=_GATE),
        ("pillarnet", "toy", 400),
        ("pillarnet", "synthetic", 400),
        ("centerpoint", "toy", 400),
        ("centerpoint", "synthetic", 400),
    ],
)
def test_centre_detector_overfits_eight_frames(
    name: str, source: str, steps: int, tmp_path_factory: pytest.TempPathFactory
) -> None:
    frames = eight_frames(source, tmp_path_factory)
    assert run_overfit(name, frames, steps=steps) >= 90.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "source", "steps"),
    [("pointpillars", "toy", 80), ("pillarnet", "toy-sparse-ground", 300)],
)
def test_the_learning_gate_passes_under_bfloat16_autocast(
    name: str, source: str, steps: int, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """The learning gate's two overfits, trained under bfloat16 autocast (what the engine's
    mixed precision uses on a GPU that has it) with the same steps, still reach AP >= 90."""
    frames = eight_frames(source, tmp_path_factory)
    assert run_overfit(name, frames, steps=steps, autocast_dtype=torch.bfloat16) >= 90.0
