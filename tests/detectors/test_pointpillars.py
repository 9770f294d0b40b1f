"""PointPillars: the published parameter count, forward/backward, eval detections, overfitting."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from cod_core.structures import collate
from cod_core.testing import toy_frames
from cod_detectors.models.pointpillars import PointPillars, detector_spec


def count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def test_kitti_preset_has_the_published_parameter_count() -> None:
    model = detector_spec().create("kitti")
    assert count(model) == 4_834_888
    # the plan's shapes: 432 x 496 pillars, head at stride 2 with 6 anchors per location
    assert model.scatter.nx == 432 and model.scatter.ny == 496
    assert model.head.feature_map_size == (248, 216)
    assert model.head.num_anchors_per_location == 6
    assert model.max_voxels == {True: 16000, False: 40000}


def test_tiny_forward_backward_and_eval() -> None:
    torch.manual_seed(0)
    model = detector_spec().create("tiny")
    assert isinstance(model, PointPillars) and model.class_names == ("Car", "Pedestrian", "Cyclist")
    batch = collate(toy_frames(2, seed=3), None)
    out = model(batch)
    assert set(out.losses) == {"loss_cls", "loss_box", "loss_dir"}
    total = sum(out.losses.values())
    assert torch.isfinite(total) and total.item() > 0
    total.backward()
    assert model.head.conv_box.weight.grad.abs().sum() > 0
    assert model.vfe.layers[0].linear.weight.grad.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        first = model(batch).detections
        second = model(batch).detections
    assert len(first) == 2
    for a, b in zip(first, second):
        assert a.boxes.shape[1] == 7 and not a.boxes.requires_grad
        assert torch.equal(a.boxes, b.boxes) and torch.equal(a.scores, b.scores)


def test_empty_cloud_and_single_class() -> None:
    model = detector_spec().create("tiny", class_names=("Car",))
    assert model.head.num_anchors_per_location == 2
    frames = toy_frames(1, class_names=("Car",))
    frames[0].points = np.zeros((0, 4), np.float32)
    out = model(collate(frames, None))
    assert torch.isfinite(sum(out.losses.values()))
    assert len(out.detections) == 1


def test_unknown_class_and_bad_grid_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="no anchors for classes"):
        detector_spec().create("tiny", class_names=("Tram",))
    with pytest.raises(ValueError, match="one z layer"):
        detector_spec().create("tiny", voxel_size=[0.32, 0.32, 0.5])


def synthetic_frames(n: int = 8) -> list:
    """``n`` frames of the synthetic generator read back through the ``kitti`` adapter."""
    synthetic = pytest.importorskip("cod_datasets.synthetic")
    if not hasattr(synthetic, "write_synthetic_dataset"):
        pytest.skip("cod_datasets.synthetic.write_synthetic_dataset is not available yet")
    import tempfile
    from pathlib import Path

    from cod_core.plugins import get_dataset

    root = Path(tempfile.mkdtemp(prefix="cod-overfit-"))
    # all 8 frames in the train split, cars crowded into the first 40 m (more moderate cars)
    synthetic.write_synthetic_dataset(
        out_dir=root,
        format="kitti",
        frames=n,
        seed=0,
        split={"train": n},
        cars=(20, 30),
        s_window=(4.0, 40.0),
    )
    return list(get_dataset("kitti").build(root, "train"))


def moderate_cars(frames: list) -> int:
    """KITTI moderate Car labels: 2D height >= 25 px, occlusion <= 1, truncation <= 0.3."""
    total = 0
    for f in frames:
        a = f.annotations.to_numpy()
        height = a.boxes2d[:, 3] - a.boxes2d[:, 1]
        names = np.array(a.names, dtype=str)
        total += int(
            ((names == "Car") & (height >= 25) & (a.occlusion <= 1) & (a.truncation <= 0.3)).sum()
        )
    return total


def toy_car_frames(n: int = 8) -> list:
    # 5-7 cars a frame: the devkit's R40 sampling caps AP at (true positives) / 40, so the
    # frames need at least 40 moderate cars for AP >= 90 to be reachable at all.
    return toy_frames(n, seed=1, class_names=("Car",), objects_per_frame=(5, 7))


@pytest.mark.slow
@pytest.mark.parametrize("source", ["toy", "synthetic"])
def test_tiny_overfits_eight_frames(source: str) -> None:
    from cod_detectors.overfit import kitti_ap, train_steps

    frames = toy_car_frames() if source == "toy" else synthetic_frames()
    # The devkit keeps at most one score threshold per true positive, so with n moderate cars
    # R40 AP cannot exceed 100 (n - 1) / 40: the 8 synthetic frames hold fewer than 37, and
    # there the bar is 90 % of that ceiling (every moderate car found at precision ~1).
    ceiling = min(100.0, 100.0 * (moderate_cars(frames) - 1) / 40.0)
    torch.manual_seed(0)
    model = detector_spec().create("tiny", class_names=("Car",))
    start = time.perf_counter()
    train_steps(model, frames, steps=150, batch_size=2, lr=3e-3)
    ap = kitti_ap(model, frames)  # Car, 3D, moderate, R40, IoU 0.5
    elapsed = time.perf_counter() - start
    print(
        f"pointpillars tiny on {source} frames: Car 3D moderate R40 AP {ap:.2f}"
        f" (ceiling {ceiling:.1f}) in {elapsed:.0f} s"
    )
    assert ap >= 0.9 * ceiling if ceiling < 100.0 else ap >= 90.0
