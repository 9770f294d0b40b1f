"""End to end over the packages that exist today: synthetic KITTI files → the kitti adapter →
LiDAR boxes → KITTI result files → ``cod eval cp`` (cod-eval through the cod plugin).

The ``projection`` baseline of DESIGN.md takes each 3D box's 2D box from its projected corners.
With the true calibration those 2D boxes are consistent with the image; with a misaligned
camera–LiDAR calibration they are not, and Consistency Precision must show it. (Ground-truth
3D boxes stand in for a detector's, so any loss of CP comes from the calibration alone.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cod_core.cli.main import cli
from cod_core.geometry import (
    CalibrationNoise,
    boxes3d_to_boxes2d,
    lidar_to_camera_boxes,
    observation_angle,
)
from cod_core.plugins import get_dataset
from cod_datasets.synthetic import write_synthetic_dataset
from cod_eval import KittiObjects, format_kitti_lines


@pytest.fixture(scope="module")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("synthetic-kitti")
    return write_synthetic_dataset(
        out_dir=root, format="kitti", frames=4, seed=21, split={"train": 4}
    )


def _write_projection_results(root: Path, out: Path, noise: CalibrationNoise | None) -> None:
    """One result file per frame: 3D columns with the true calibration, bbox through calib_used."""
    frames = get_dataset("kitti").build(root, "train", calibration_noise=noise)
    (out / "data").mkdir(parents=True)
    for frame in frames:
        ann = frame.annotations
        keep = np.asarray(ann.labels) >= 0
        boxes = np.asarray(ann.boxes3d, dtype=np.float64)[keep]
        names = np.array(ann.names)[keep]
        location, dimensions, ry = lidar_to_camera_boxes(boxes, frame.calib)
        bbox, valid = boxes3d_to_boxes2d(boxes, frame.calib_used, frame.image_size)
        objects = KittiObjects(
            frame_id=frame.frame_id,
            names=names[valid],
            alpha=observation_angle(location, ry)[valid],
            bbox=bbox[valid],
            dimensions=dimensions[valid],
            location=location[valid],
            rotation_y=ry[valid],
            score=np.ones(int(valid.sum())),
        )
        (out / "data" / f"{frame.frame_id}.txt").write_text(format_kitti_lines(objects))


def _cp(root: Path, out: Path) -> dict:
    report = out / "cp.json"
    result = CliRunner().invoke(
        cli,
        [
            "eval",
            "cp",
            str(root / "training" / "label_2"),
            str(out / "data"),
            "--json",
            str(report),
        ],
    )
    assert result.exit_code == 0, result.output
    return json.loads(report.read_text())["cp"]


def test_projection_is_consistent_with_true_calibration_and_not_with_a_misaligned_one(
    synthetic_root: Path, tmp_path: Path
) -> None:
    _write_projection_results(synthetic_root, tmp_path / "true", None)
    exact = _cp(synthetic_root, tmp_path / "true")
    assert exact["Car"]["gt"] >= 5
    # Every car's 3D box is found (3D columns are the ground truth) and its projection agrees
    # with the rendered 2D box.
    assert exact["Car"]["matched_3d"] == exact["Car"]["gt"]
    assert exact["Car"]["cp"] >= 90.0

    noise = CalibrationNoise.isotropic(rotation_deg=1.0, translation_m=0.1, seed=3)
    _write_projection_results(synthetic_root, tmp_path / "noisy", noise)
    misaligned = _cp(synthetic_root, tmp_path / "noisy")
    print(
        f"projection CP Car: true calibration {exact['Car']['cp']:.1f}, misaligned {misaligned['Car']['cp']:.1f}"
    )
    assert misaligned["Car"]["matched_3d"] == exact["Car"]["matched_3d"]  # 3D side unchanged
    assert misaligned["Car"]["cp"] <= exact["Car"]["cp"] - 15.0
