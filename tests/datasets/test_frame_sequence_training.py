"""The two training switches of a FrameSequence: a noise draw per epoch and frames kept in memory."""

from __future__ import annotations

import numpy as np
import pytest

from cod_core.geometry import CalibrationNoise, frame_seed
from cod_datasets.kitti import KittiDataset

NOISE = CalibrationNoise.isotropic(rotation_deg=0.5, translation_m=0.05, seed=4)


def test_draw_none_is_the_frames_one_seeded_draw():
    """Without ``draw`` the draw is the one evaluation always used: seeded by the frame id."""
    rng = np.random.default_rng(frame_seed(4, "000001"))
    angles = rng.normal(0.0, 1.0, 3) * np.asarray(NOISE.rotation_std)
    translation = rng.normal(0.0, 1.0, 3) * np.asarray(NOISE.translation_std)
    got_angles, got_translation = NOISE.sample("000001")
    np.testing.assert_array_equal(got_angles, angles)
    np.testing.assert_array_equal(got_translation, translation)


def test_each_draw_is_reproducible_and_different():
    draws = [NOISE.sample("000001", draw=k) for k in range(4)]
    again = NOISE.sample("000001", draw=2)
    np.testing.assert_array_equal(again[0], draws[2][0])
    fixed = NOISE.sample("000001")[0]
    angles = [fixed] + [d[0] for d in draws]
    for i in range(len(angles)):
        for j in range(i + 1, len(angles)):
            assert not np.allclose(angles[i], angles[j])


def _tr(dataset, index=0):
    return dataset[index].calib_used.Tr_velo_to_cam


def test_noise_is_fixed_per_frame_unless_drawn_per_epoch(synthetic_kitti):
    fixed = KittiDataset(synthetic_kitti, "train", calibration_noise=NOISE)
    first = _tr(fixed)
    fixed.set_epoch(3)
    np.testing.assert_array_equal(_tr(fixed), first)

    per_epoch = KittiDataset(synthetic_kitti, "train", calibration_noise=NOISE)
    per_epoch.draw_noise_per_epoch()
    by_epoch = []
    for epoch in (0, 1, 2):
        per_epoch.set_epoch(epoch)
        by_epoch.append(_tr(per_epoch))
        np.testing.assert_array_equal(_tr(per_epoch), by_epoch[-1])  # same epoch, same draw
    assert not np.allclose(by_epoch[0], by_epoch[1])
    assert not np.allclose(by_epoch[1], by_epoch[2])
    assert not np.allclose(by_epoch[0], first)
    per_epoch.set_epoch(1)
    np.testing.assert_array_equal(_tr(per_epoch), by_epoch[1])  # reproducible
    assert per_epoch.describe()["noise_per_epoch"] is True
    # the true calibration is never perturbed
    np.testing.assert_array_equal(per_epoch[0].calib.Tr_velo_to_cam, fixed[0].calib.Tr_velo_to_cam)


def test_kept_frames_are_read_once_and_equal_to_read_ones(synthetic_kitti, monkeypatch):
    plain = KittiDataset(synthetic_kitti, "train", calibration_noise=NOISE, fov_only=True)
    kept = KittiDataset(synthetic_kitti, "train", calibration_noise=NOISE, fov_only=True)
    kept.keep_frames_in_memory()
    reads: list[str] = []
    load = kept.load

    def counting_load(frame_id):
        reads.append(frame_id)
        return load(frame_id)

    monkeypatch.setattr(kept, "load", counting_load)
    for _ in range(3):
        for i in range(len(kept)):
            a, b = plain[i], kept[i]
            np.testing.assert_array_equal(a.points, b.points)
            np.testing.assert_array_equal(a.image, b.image)
            np.testing.assert_array_equal(a.annotations.boxes3d, b.annotations.boxes3d)
            np.testing.assert_array_equal(a.calib_used.Tr_velo_to_cam, b.calib_used.Tr_velo_to_cam)
    assert sorted(reads) == sorted(kept.frame_ids)


def test_kept_frames_with_noise_per_epoch_are_read_once_and_drawn_anew(
    synthetic_kitti, monkeypatch
):
    """Per-epoch noise: the frame is kept as read, and noise and crop are applied each time."""
    plain = KittiDataset(synthetic_kitti, "train", calibration_noise=NOISE, fov_only=True)
    kept = KittiDataset(synthetic_kitti, "train", calibration_noise=NOISE, fov_only=True)
    for dataset in (plain, kept):
        dataset.draw_noise_per_epoch()
    kept.keep_frames_in_memory()
    reads: list[str] = []
    load = kept.load
    monkeypatch.setattr(kept, "load", lambda frame_id: reads.append(frame_id) or load(frame_id))
    trs = []
    for epoch in (0, 1):
        plain.set_epoch(epoch)
        kept.set_epoch(epoch)
        a, b = plain[0], kept[0]
        np.testing.assert_array_equal(a.calib_used.Tr_velo_to_cam, b.calib_used.Tr_velo_to_cam)
        np.testing.assert_array_equal(a.points, b.points)
        trs.append(b.calib_used.Tr_velo_to_cam)
    assert not np.allclose(trs[0], trs[1])
    assert reads == [kept.frame_ids[0]]


def test_a_caller_that_writes_into_a_kept_frame_does_not_change_it(synthetic_kitti):
    kept = KittiDataset(synthetic_kitti, "train")
    kept.keep_frames_in_memory()
    first = kept[0]
    expected = first.points.copy()
    first.points[:] = np.nan
    first.image[:] = 0
    first.annotations.boxes3d[:] = 0
    again = kept[0]
    np.testing.assert_array_equal(again.points, expected)
    assert again.image.any()
    assert np.abs(again.annotations.boxes3d).sum() > 0


@pytest.mark.parametrize("train", [True, False])
def test_engine_turns_both_on_for_training_only(synthetic_kitti, train):
    from cod_core.engine import load_run_config
    from cod_core.engine.data import build_dataset

    config = load_run_config(
        "tiny",
        overrides=[
            'data.dataset="kitti"',
            f'data.root="{synthetic_kitti}"',
            'data.calibration_noise="paper"',
            "data.cache_frames=true",
            "data.noise_per_epoch=true",
        ],
    )
    dataset = build_dataset(config, "train", train=train)
    assert dataset.noise_per_epoch is train
    assert (dataset._kept is not None) is train


def test_default_training_keeps_one_draw_per_frame(synthetic_kitti):
    """The default (measured on synthetic seed 1 at the tiny budget, see the README): each
    training frame keeps its one seeded draw, and frames are read from disk."""
    from cod_core.engine import load_run_config
    from cod_core.engine.data import build_dataset

    config = load_run_config(
        "tiny",
        overrides=['data.dataset="kitti"', f'data.root="{synthetic_kitti}"',
                   'data.calibration_noise="paper"'],
    )  # fmt: skip
    dataset = build_dataset(config, "train", train=True)
    assert dataset.noise_per_epoch is False and dataset._kept is None


@pytest.mark.parametrize("train", [True, False])
def test_the_given_crop_reaches_training_only(synthetic_kitti, train):
    """``data.train_crop = "given"``: a training frame's points are the noise-free crop while its
    ``calib_used`` is noisy; evaluation, and training by default, crop through ``calib_used``."""
    from cod_core.engine import load_run_config
    from cod_core.engine.data import build_dataset

    base = ['data.dataset="kitti"', f'data.root="{synthetic_kitti}"',
            'data.calibration_noise="rot=0.05"']  # fmt: skip
    given = build_dataset(
        load_run_config("tiny", overrides=[*base, 'data.train_crop="given"']), "train", train=train
    )
    default = build_dataset(load_run_config("tiny", overrides=base), "train", train=train)
    clean = KittiDataset(synthetic_kitti, "train", fov_only=True)
    assert given.describe()["crop_calibration"] == ("calib" if train else "calib_used")
    assert default.describe()["crop_calibration"] == "calib_used"
    moved = 0
    for i in range(len(clean)):
        a, b, c = given[i], default[i], clean[i]
        assert not np.allclose(a.calib_used.Tr_velo_to_cam, a.calib.Tr_velo_to_cam)
        np.testing.assert_array_equal(a.calib_used.Tr_velo_to_cam, b.calib_used.Tr_velo_to_cam)
        # training: the noise-free crop; evaluation: the default crop through calib_used
        np.testing.assert_array_equal(a.points, c.points if train else b.points)
        moved += b.points.shape != c.points.shape
    assert moved > 0  # 0.05 rad moves the noisy crop's edge past some points


def test_a_dataset_without_the_given_crop_is_refused_not_cropped_noisily(
    synthetic_kitti, monkeypatch
):
    """A plugin dataset that is not a FrameSequence cannot take ``train_crop = "given"``: a clear
    error, never a training that silently crops through the noisy calibration."""
    import cod_core.plugins
    from cod_core.engine import load_run_config
    from cod_core.engine.data import build_dataset
    from cod_core.errors import CodInputError

    frames = list(KittiDataset(synthetic_kitti, "train"))

    class ListDataset:  # a registered dataset's build result: frames, no training switches
        @staticmethod
        def build(root, split, **options):
            return frames

    monkeypatch.setattr(cod_core.plugins, "get_dataset", lambda name: ListDataset)
    base = ['data.dataset="listed"', f'data.root="{synthetic_kitti}"',
            'data.calibration_noise="paper"']  # fmt: skip
    given = load_run_config("tiny", overrides=[*base, 'data.train_crop="given"'])
    with pytest.raises(CodInputError, match=r"'listed' cannot crop its training points"):
        build_dataset(given, "train", train=True)
    assert build_dataset(given, "train", train=False) is frames  # evaluation: no switch needed
    noisy = load_run_config("tiny", overrides=base)
    assert build_dataset(noisy, "train", train=True) is frames
