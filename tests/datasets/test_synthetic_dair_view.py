"""Synthetic DAIR-V2X-I: the pole camera's near field is clear, and half-resolution sets keep
the DAIR format with intrinsics scaled to match (issue 12)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cod_core.geometry import boxes3d_to_boxes2d
from cod_datasets.dair import DairV2XIDataset
from cod_datasets.synthetic import write_synthetic_dataset
from cod_datasets.synthetic.camera import camera_hits
from cod_datasets.synthetic.dair_writer import scaled_label_rules
from cod_datasets.synthetic.near_field import NearField
from cod_datasets.synthetic.primitives import BOX, ELLIPSOID, Material
from cod_datasets.synthetic.rigs import dair_rig
from cod_datasets.synthetic.settings import dair_scene_options
from cod_datasets.synthetic.writer import frame_rng, render_frame

NEAR_M = 15.0
MAX_COVER = 0.30
MIN_LABELLED = 3


def _view_report(seed: int, index: int, image_scale: float) -> tuple[int, float, str]:
    """(labelled objects, largest image share of one background occluder nearer than 15 m, its
    material) of one DAIR frame, as the writer makes it."""
    rig = dair_rig(image_scale=image_scale)
    scene, _, _, labels = render_frame(
        rig, dair_scene_options(), frame_rng(seed, index), scaled_label_rules(image_scale)
    )
    hits = camera_hits(scene, rig)
    distance = hits.t * rig.pixel_dir_norm
    near = (hits.prim >= 0) & (distance < NEAR_M)
    ids, counts = np.unique(hits.prim[near], return_counts=True)
    prims = scene.prims
    background = (prims.object_index[ids] < 0) & (prims.material[ids] != Material.PAVEMENT)
    if not background.any():
        return len(labels.objects), 0.0, "-"
    worst = int(np.argmax(np.where(background, counts, -1)))
    share = counts[worst] / hits.prim.size
    return len(labels.objects), float(share), Material(int(prims.material[ids[worst]])).name


def _check_frames(seed: int, indices: range, image_scale: float) -> None:
    bad = []
    for i in indices:
        n, share, material = _view_report(seed, i, image_scale)
        if n < MIN_LABELLED or share > MAX_COVER:
            bad.append((i, n, round(share, 3), material))
    assert not bad, f"frames (index, labelled, occluder share, material): {bad}"


def test_near_field_clear_30_frames_half_resolution():
    """The issue's bar on the first 30 frames at the ``cod run`` resolution.

    Frames 15 and 18 are among them: before the near field was kept clear, frame 15 showed
    nothing but leaves (0 objects), frame 18 one canopy a few metres away over 41 % of the image
    (21 of the first 100 frames failed then; the slow suite checks all 100).
    """
    _check_frames(0, range(30), image_scale=0.5)


@pytest.mark.slow
def test_near_field_clear_100_frames_half_resolution():
    """The same bar on a 100-frame set (about a minute of CPU on a 2.0 GHz core)."""
    _check_frames(0, range(100), image_scale=0.5)


@pytest.mark.slow
def test_near_field_clear_100_frames_full_resolution():
    """The same at 1920×1080 (about a minute of CPU)."""
    _check_frames(0, range(100), image_scale=1.0)


def test_near_field_geometry():
    rig = dair_rig()
    field = NearField.of_camera(rig)
    eye = field.origin
    forward = np.array([np.cos(np.deg2rad(13.0)), 0.0, -np.sin(np.deg2rad(13.0))])
    sphere = dict(kind=ELLIPSOID, rot=np.eye(3), size=np.array([1.3, 1.3, 1.3]))
    assert field.touches(center=eye, **sphere)  # the camera inside a canopy
    assert field.touches(center=eye + 8.0 * forward, **sphere)  # straight ahead, 8 m
    assert not field.touches(center=eye + 25.0 * forward, **sphere)  # beyond the reach
    assert not field.touches(center=eye - 5.0 * forward, **sphere)  # behind the camera
    assert not field.touches(center=eye + np.array([0.0, 0.0, 6.0]), **sphere)  # above the view
    wall = dict(kind=BOX, rot=np.eye(3), size=np.array([10.0, 0.5, 5.0]))
    assert field.touches(center=eye + np.array([10.0, 0.0, -3.0]), **wall)
    assert not field.touches(center=eye + np.array([10.0, 20.0, -3.0]), **wall)  # off to the side


def test_half_resolution_keeps_the_dair_format(tmp_path):
    root = write_synthetic_dataset(
        out_dir=tmp_path / "half",
        format="dair-v2x-i",
        frames=1,
        seed=3,
        split={"train": 1},
        image_scale=0.5,
    )
    intrinsic = json.loads((root / "calib/camera_intrinsic/000000.json").read_text())
    assert (intrinsic["height"], intrinsic["width"]) == (540, 960)
    full_K = dair_rig().calib.P2[:, :3]
    K = np.array(intrinsic["cam_K"]).reshape(3, 3)
    np.testing.assert_allclose(K[:2], full_K[:2] * 0.5)
    np.testing.assert_allclose(K[2], [0.0, 0.0, 1.0])
    meta = json.loads((root / "synthetic_meta.json").read_text())
    assert meta["image_scale"] == 0.5 and meta["image_size"] == [540, 960]
    frame = DairV2XIDataset(root, "train", use_true_calibration=True)[0]
    assert frame.image.shape == (540, 960, 3)
    ann = frame.annotations
    assert len(ann) >= MIN_LABELLED
    clear = (np.asarray(ann.occlusion) == 0) & (np.asarray(ann.truncation) == 0)
    projected, valid = boxes3d_to_boxes2d(np.asarray(ann.boxes3d, np.float64)[clear], frame.calib)
    boxes2d = np.asarray(ann.boxes2d, np.float64)[clear]
    assert valid.all() and clear.sum() >= 2
    x1, y1 = np.maximum(projected[:, 0], boxes2d[:, 0]), np.maximum(projected[:, 1], boxes2d[:, 1])
    x2, y2 = np.minimum(projected[:, 2], boxes2d[:, 2]), np.minimum(projected[:, 3], boxes2d[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda b: (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])  # noqa: E731
    iou = inter / (area(projected) + area(boxes2d) - inter)
    assert iou.mean() >= 0.8, iou


def test_image_scale_is_dair_only_and_in_range(tmp_path):
    with pytest.raises(ValueError, match="image_scale applies to the DAIR-V2X-I format"):
        write_synthetic_dataset(out_dir=tmp_path / "k", frames=1, seed=0, image_scale=0.5)
    with pytest.raises(ValueError, match=r"image_scale must be in \(0, 1\]"):
        write_synthetic_dataset(
            out_dir=tmp_path / "d", format="dair-v2x-i", frames=1, seed=0, image_scale=2.0
        )
    assert not (tmp_path / "k").exists() and not (tmp_path / "d").exists()
