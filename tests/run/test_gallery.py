"""The gallery reads result files back into the LiDAR boxes they were written from (KITTI and
the tilted DAIR camera alike) and draws one picture per frame."""

from __future__ import annotations

import numpy as np
import pytest

from cod_core.benchmark.gallery import GalleryCell, detections_as_annotations, render_gallery_frame
from cod_core.engine.noise import parse_calibration_noise
from cod_core.kitti_objects import frame_to_kitti
from cod_core.plugins import get_dataset
from cod_eval import write_kitti_file


@pytest.fixture(scope="module", params=["kitti", "dair-v2x-i"])
def frame(request, tmp_path_factory):
    from cod_datasets.synthetic import write_synthetic_dataset

    root = tmp_path_factory.mktemp(request.param)
    write_synthetic_dataset(out_dir=root, format=request.param, frames=2, seed=5, split={"val": 2})
    frames = get_dataset(request.param).build(root, "val")
    chosen = next(f for f in frames if len(f.annotations) >= 2)
    return chosen


def _results_from_ground_truth(frame, out_dir):
    objects = frame_to_kitti(frame)
    keep = objects.names != "DontCare"
    objects = type(objects)(
        frame_id=frame.frame_id,
        names=objects.names[keep],
        alpha=objects.alpha[keep],
        bbox=objects.bbox[keep],
        dimensions=objects.dimensions[keep],
        location=objects.location[keep],
        rotation_y=objects.rotation_y[keep],
        score=np.linspace(0.9, 0.5, int(keep.sum())),
    )
    return write_kitti_file(out_dir / "data" / f"{frame.frame_id}.txt", objects)


def test_result_lines_come_back_as_the_lidar_boxes(frame, tmp_path):
    path = _results_from_ground_truth(frame, tmp_path)
    annotations, ids = detections_as_annotations(path, frame, min_score=0.0)
    truth = np.asarray(frame.annotations.boxes3d, np.float64)
    assert list(ids) == list(range(len(truth)))
    back = np.asarray(annotations.boxes3d, np.float64)
    # the files keep two decimals: centres and sizes to 1 cm, the yaw to the written angle
    np.testing.assert_allclose(back[:, :6], truth[:, :6], atol=0.02)
    yaw_error = np.angle(np.exp(1j * (back[:, 6] - truth[:, 6])))
    assert np.abs(yaw_error).max() < 0.02
    np.testing.assert_allclose(annotations.boxes2d, frame.annotations.boxes2d, atol=0.01)


def test_gallery_picture_has_a_cell_per_method_and_calibration(frame, tmp_path):
    _results_from_ground_truth(frame, tmp_path)
    noisy = parse_calibration_noise("paper", seed=0)
    grid = [
        [
            GalleryCell(title=f"m{r} n{c}", result_dir=tmp_path, noise=(None, noisy)[c])
            for c in (0, 1)
        ]
        for r in (0, 1)
    ]
    picture = render_gallery_frame(frame, grid)
    width = frame.image.shape[1]
    assert picture.dtype == np.uint8 and picture.shape[2] == 3
    assert picture.shape[1] == 2 * (width // 2)
    # the left (true) and right (noisy) camera panels differ only where the projections moved
    top = picture[:, : width // 2], picture[:, width // 2 :]
    assert top[0].shape == top[1].shape and not np.array_equal(top[0], top[1])
