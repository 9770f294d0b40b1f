"""The ``layout="parking"`` scene option: car-dense frames with enough KITTI-moderate cars for
the devkit's R40 protocol to allow AP 100 on 8 frames (41 or more moderate cars)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cod_datasets.kitti import KittiDataset
from cod_datasets.synthetic import write_synthetic_dataset
from cod_eval.kitti_classes import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT

#: The dense car park of the overfit tests.
PARKING = {"layout": "parking", "cars": (30, 30), "van_fraction": 0.0}
MODERATE = 1  # index into cod_eval's difficulty tables


def moderate_cars(frame) -> int:
    """Car labels the devkit counts at moderate difficulty (``cleanData``: height > 25 px,
    occlusion <= 1, truncation <= 0.3)."""
    a = frame.annotations.to_numpy()
    names = np.array(a.names, dtype=str)
    height = a.boxes2d[:, 3] - a.boxes2d[:, 1]
    counted = (
        (names == "Car")
        & (height > MIN_HEIGHT[MODERATE])
        & (a.occlusion <= MAX_OCCLUSION[MODERATE])
        & (a.truncation <= MAX_TRUNCATION[MODERATE])
    )
    return int(counted.sum())


@pytest.fixture(scope="module")
def parking_root(tmp_path_factory: pytest.TempPathFactory):
    return write_synthetic_dataset(
        out_dir=tmp_path_factory.mktemp("parking"), frames=8, seed=0, split={"train": 8}, **PARKING
    )


def test_eight_parking_frames_hold_41_moderate_cars(parking_root):
    counts = [moderate_cars(f) for f in KittiDataset(parking_root, "train")]
    assert len(counts) == 8
    assert min(counts) >= 6, counts
    assert sum(counts) >= 41, counts


def test_parking_cars_are_parked_in_rows(parking_root):
    for frame in KittiDataset(parking_root, "train"):
        a = frame.annotations.to_numpy()
        cars = np.array(a.names, dtype=str) == "Car"
        boxes = np.asarray(a.boxes3d)[cars]
        # nose in or nose out along the lot (the rig drives along it, yaw within a few degrees)
        heading = np.abs(np.sin(boxes[:, 6]))
        assert heading.max() < 0.25
        # rows of bays ahead of the rig, within the lot's rows (6-42 m ahead)
        assert boxes[:, 0].min() > 3.0 and boxes[:, 0].max() < 48.0


def test_layout_is_recorded_and_deterministic(parking_root, tmp_path):
    meta = json.loads((parking_root / "synthetic_meta.json").read_text())
    assert meta["scene_options"]["layout"] == "parking"
    again = write_synthetic_dataset(
        out_dir=tmp_path / "again", frames=1, seed=0, split={"train": 1}, **PARKING
    )
    for rel in ("training/velodyne/000000.bin", "training/label_2/000000.txt"):
        assert (again / rel).read_bytes() == (parking_root / rel).read_bytes(), rel


def test_unknown_layout_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="unknown scene layout 'mall'"):
        write_synthetic_dataset(out_dir=tmp_path, frames=1, seed=0, layout="mall")


def test_progress_callback_counts_every_frame(tmp_path) -> None:
    from cod_datasets.synthetic import write_synthetic_dataset

    calls: list[tuple[int, int]] = []
    write_synthetic_dataset(
        out_dir=tmp_path / "k", frames=2, seed=1, on_frame=lambda d, t: calls.append((d, t))
    )
    assert calls == [(1, 2), (2, 2)]
    calls.clear()
    write_synthetic_dataset(
        out_dir=tmp_path / "d",
        format="dair-v2x-i",
        frames=1,
        seed=1,
        on_frame=lambda d, t: calls.append((d, t)),
    )
    assert calls == [(1, 1)]
