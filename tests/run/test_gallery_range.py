"""The gallery's bird's-eye panel fits the frame's objects: a detection far sideways or far ahead
is drawn, not dropped silently (the panel used to be fixed at -5..60 m forward, ±14.6 m)."""

from __future__ import annotations

import numpy as np
import pytest

from cod_core.benchmark.gallery import GalleryCell, detections_as_annotations, render_gallery_frame
from cod_core.kitti_objects import frame_to_kitti
from cod_core.plugins import get_dataset
from cod_eval import write_kitti_file


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    from cod_datasets.synthetic import write_synthetic_dataset

    root = tmp_path_factory.mktemp("kitti")
    write_synthetic_dataset(out_dir=root, format="kitti", frames=2, seed=5, split={"val": 2})
    return next(f for f in get_dataset("kitti").build(root, "val") if len(f.annotations) >= 2)


def _write(frame, out_dir, shift):
    """Result lines from the frame's ground truth, every box moved by ``shift(i)`` (camera
    frame: x right, z forward)."""
    objects = frame_to_kitti(frame)
    keep = np.flatnonzero(objects.names != "DontCare")
    location = objects.location[keep].copy()
    for row, _ in enumerate(keep):
        location[row] += shift(row)
    objects = type(objects)(
        frame_id=frame.frame_id,
        names=objects.names[keep],
        alpha=objects.alpha[keep],
        bbox=objects.bbox[keep],
        dimensions=objects.dimensions[keep],
        location=location,
        rotation_y=objects.rotation_y[keep],
        score=np.full(len(keep), 0.9),
    )
    return write_kitti_file(out_dir / "data" / f"{frame.frame_id}.txt", objects)


def _far(row):
    # the first box 66 m ahead, the others 16-20 m to the side (the tester's frame)
    if row == 0:
        return np.array([0.0, 0.0, 66.0 + 0.0])
    return np.array([18.0 if row % 2 else -18.0, 0.0, 0.0])


def _grid(result_dir):
    return [[GalleryCell(title="cod", result_dir=result_dir, noise=None)]]


def test_the_panel_grows_to_hold_detections_far_to_the_side(frame, tmp_path):
    near, far = tmp_path / "near", tmp_path / "far"
    _write(frame, near, lambda row: np.zeros(3))
    _write(frame, far, _far)
    near_picture = render_gallery_frame(frame, _grid(near))
    far_picture = render_gallery_frame(frame, _grid(far))
    assert far_picture.shape[1] == near_picture.shape[1]
    # the far detections need a taller bird's-eye panel (a fixed panel kept one height)
    assert far_picture.shape[0] > near_picture.shape[0]


def test_the_range_holds_every_detection_and_the_ground_truth(frame, tmp_path):
    from cod_core.benchmark.gallery import BEV_ASPECT, BEV_MAX_ASPECT, BEV_RANGE, bev_extent

    path = _write(frame, tmp_path, _far)
    detections, _ids = detections_as_annotations(path, frame)
    boxes = np.asarray(detections.boxes3d, np.float64)
    assert boxes[:, 0].max() > 60 and np.abs(boxes[:, 1]).max() > 15  # beyond the old panel
    truth = np.asarray(frame.annotations.boxes3d, np.float64)
    extent = bev_extent([truth, boxes])
    assert extent.outside(boxes) == 0 and extent.outside(truth) == 0
    assert extent.x_range[0] <= BEV_RANGE[0] and extent.x_range[1] >= boxes[:, 0].max() + 2
    assert np.abs(boxes[:, 1]).max() + 2 <= extent.half_width
    assert BEV_ASPECT <= extent.aspect <= BEV_MAX_ASPECT
    # nothing to fit: the panel of old; a box far beyond the farthest reach is counted outside
    assert bev_extent([]).x_range == BEV_RANGE and bev_extent([]).aspect == BEV_ASPECT
    lost = np.array([[400.0, 0.0, -1.0, 4.0, 1.8, 1.5, 0.0]])
    assert bev_extent([lost]).outside(lost) == 1


def test_a_panel_too_tall_is_widened_forward_not_squeezed(frame):
    from cod_core.benchmark.gallery import BEV_MAX_ASPECT, bev_extent

    wide = np.array(
        [[10.0, 50.0, -1.0, 4.0, 1.8, 1.5, 0.0], [10.0, -50.0, -1.0, 4.0, 1.8, 1.5, 0.0]]
    )
    extent = bev_extent([wide])
    assert extent.aspect == BEV_MAX_ASPECT and extent.outside(wide) == 0
