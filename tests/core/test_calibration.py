"""Calibration parsing (KITTI txt, DAIR-V2X-I JSON), bad input, and calibration noise."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from cod_core.errors import CodInputError
from cod_core.geometry import (
    Calibration,
    CalibrationNoise,
    angles_from_rotation,
    rotation_from_angles,
)
from cod_core.toy_data import kitti_like_calibration


def _write_kitti(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "000042.txt"
    path.write_text(text)
    return path


def test_kitti_file_parses(kitti_samples: Path) -> None:
    calib = Calibration.from_kitti_file(kitti_samples / "training" / "calib" / "000000.txt")
    assert calib.P2[0, 0] == pytest.approx(707.0493)
    assert calib.Tr_velo_to_cam[2, 3] == pytest.approx(-0.3321029)
    assert calib.velo_to_rect.shape == (4, 4)
    again = Calibration.from_kitti_text(calib.to_kitti_text())
    assert again.allclose(calib, atol=1e-12)


def test_missing_tr_velo_to_cam_names_file_and_key(tmp_path: Path) -> None:
    text = kitti_like_calibration().to_kitti_text()
    text = "\n".join(line for line in text.splitlines() if not line.startswith("Tr_velo_to_cam"))
    path = _write_kitti(tmp_path, text)
    with pytest.raises(CodInputError) as info:
        Calibration.from_kitti_file(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and "Tr_velo_to_cam" in message


def test_non_numeric_entry_names_file_and_key(tmp_path: Path) -> None:
    text = kitti_like_calibration().to_kitti_text().replace("R0_rect: 1.0", "R0_rect: one", 1)
    assert "R0_rect: one" in text
    path = _write_kitti(tmp_path, text)
    with pytest.raises(
        CodInputError, match=r"000042\.txt: key 'R0_rect' holds a non-numeric entry"
    ):
        Calibration.from_kitti_file(path)


def test_wrong_shape_names_file_and_key(tmp_path: Path) -> None:
    lines = kitti_like_calibration().to_kitti_text().splitlines()
    lines = [line + " 0.0" if line.startswith("P2:") else line for line in lines]
    path = _write_kitti(tmp_path, "\n".join(lines))
    with pytest.raises(CodInputError, match=r"000042\.txt: key 'P2' has 13 values, expected 12"):
        Calibration.from_kitti_file(path)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CodInputError, match="calibration file not found"):
        Calibration.from_kitti_file(tmp_path / "nope.txt")


def test_dair_json(tmp_path: Path) -> None:
    intrinsic = tmp_path / "camera_intrinsic.json"
    extrinsic = tmp_path / "virtuallidar_to_camera.json"
    K = [2183.37, 0.0, 940.59, 0.0, 2329.01, 567.57, 0.0, 0.0, 1.0]
    intrinsic.write_text(json.dumps({"cam_D": [0, 0, 0, 0, 0], "cam_K": K}))
    R = [[-0.03, -0.99, 0.01], [-0.24, 0.0, -0.97], [0.97, -0.03, -0.24]]
    extrinsic.write_text(json.dumps({"rotation": R, "translation": [[-2.7], [5.6], [1.9]]}))
    calib = Calibration.from_dair_json(
        intrinsic_path=intrinsic, extrinsic_path=extrinsic, image_size=(1080, 1920)
    )
    np.testing.assert_allclose(calib.P2[:, :3], np.array(K).reshape(3, 3))
    np.testing.assert_allclose(calib.Tr_velo_to_cam[:, 3], [-2.7, 5.6, 1.9])
    np.testing.assert_allclose(calib.R0_rect, np.eye(3))
    extrinsic.write_text(json.dumps({"rotation": R}))
    with pytest.raises(CodInputError, match="missing key 'translation'"):
        Calibration.from_dair_json(intrinsic_path=intrinsic, extrinsic_path=extrinsic)


def test_zero_noise_is_identity() -> None:
    calib = kitti_like_calibration()
    assert CalibrationNoise().apply(calib, "000001") is calib
    tiny = CalibrationNoise(rotation_std=(0, 0, 0), translation_std=(0, 0, 0), seed=3)
    assert tiny.apply(calib, "x").allclose(calib, atol=0)


def test_noise_statistics_and_seeding() -> None:
    calib = kitti_like_calibration()
    noise = CalibrationNoise(
        rotation_std=(0.01, 0.02, 0.03), translation_std=(0.1, 0.2, 0.05), seed=7
    )
    R, t = calib.Tr_velo_to_cam[:, :3], calib.Tr_velo_to_cam[:, 3]
    angles, translations = [], []
    for i in range(10_000):
        noisy = noise.apply(calib, f"{i:06d}").Tr_velo_to_cam
        R_n = noisy[:, :3] @ R.T  # composed on the left: noisy R = R_n @ R
        angles.append(angles_from_rotation(R_n))
        translations.append(noisy[:, 3] - R_n @ t)
    angles, translations = np.array(angles), np.array(translations)
    np.testing.assert_allclose(angles.std(axis=0), noise.rotation_std, rtol=0.05)
    np.testing.assert_allclose(translations.std(axis=0), noise.translation_std, rtol=0.05)
    assert np.abs(angles.mean(axis=0)).max() < 0.001
    # The same seed and frame give the same calibration; another frame or seed does not.
    a = noise.apply(calib, "000123").Tr_velo_to_cam
    assert np.array_equal(a, noise.apply(calib, "000123").Tr_velo_to_cam)
    assert not np.array_equal(a, noise.apply(calib, "000124").Tr_velo_to_cam)
    other = CalibrationNoise(
        rotation_std=noise.rotation_std, translation_std=noise.translation_std, seed=8
    )
    assert not np.array_equal(a, other.apply(calib, "000123").Tr_velo_to_cam)
    # Only Tr_velo_to_cam changes.
    noisy = noise.apply(calib, "000123")
    assert np.array_equal(noisy.P2, calib.P2) and np.array_equal(noisy.R0_rect, calib.R0_rect)


def test_rotation_angles_round_trip() -> None:
    rng = np.random.default_rng(0)
    angles = rng.uniform(-1.2, 1.2, (100, 3))
    R = rotation_from_angles(angles)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(angles_from_rotation(R), angles, atol=1e-12)


def _kitti_text_with(replace: dict[str, str] | None = None, extra: str = "") -> str:
    """The toy calibration as KITTI text, with whole lines replaced by key and lines appended."""
    lines = kitti_like_calibration().to_kitti_text().splitlines()
    replace = replace or {}
    lines = [replace.get(line.split(":")[0], line) for line in lines]
    return "\n".join(lines) + "\n" + extra


_SINGULAR_R0 = "R0_rect: " + " ".join(["1", "0", "0", "0", "1", "0", "0", "0", "0"])
_ZERO_TR = "Tr_velo_to_cam: " + " ".join(["0"] * 9 + ["0.1", "0.2", "0.3"])
_ZERO_P2 = "P2: " + " ".join(["0"] * 12)


@pytest.mark.parametrize(
    "text,message",
    [
        (_kitti_text_with(extra="P2: " + " ".join(["1"] * 12) + "\n"), r"key 'P2' given twice"),
        (_kitti_text_with(extra="Tr_imu_to_velo: 1\n"), r"key 'Tr_imu_to_velo' given twice"),
        (
            _kitti_text_with(extra="R_rect: 1 0 0 0 1 0 0 0 1\n"),
            r"key 'R0_rect' given twice \(as 'R0_rect' and 'R_rect'\)",
        ),
        (_kitti_text_with({"R0_rect": _SINGULAR_R0}), r"key 'R0_rect' is singular"),
        (_kitti_text_with({"Tr_velo_to_cam": _ZERO_TR}), r"key 'Tr_velo_to_cam' is singular"),
        (_kitti_text_with({"P2": _ZERO_P2}), r"key 'P2' is singular"),
    ],
    ids=[
        "duplicate-P2",
        "duplicate-other-key",
        "duplicate-alias",
        "singular-R0",
        "zero-Tr",
        "zero-P2",
    ],
)
def test_bad_kitti_calibration_is_one_line(tmp_path: Path, text: str, message: str) -> None:
    path = _write_kitti(tmp_path, text)
    with pytest.raises(CodInputError, match=message) as info:
        Calibration.from_kitti_file(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_duplicate_key_names_both_lines(tmp_path: Path) -> None:
    text = _kitti_text_with(extra="P2: " + " ".join(["1"] * 12) + "\n")
    path = _write_kitti(tmp_path, text)
    with pytest.raises(CodInputError, match=r"\(lines 3 and 8\)"):
        Calibration.from_kitti_file(path)


def _dair_pair(tmp_path: Path, *, intrinsic: str, extrinsic: str) -> tuple[Path, Path]:
    (tmp_path / "i.json").write_text(intrinsic)
    (tmp_path / "e.json").write_text(extrinsic)
    return tmp_path / "i.json", tmp_path / "e.json"


_K = json.dumps({"cam_K": [2000.0, 0, 960, 0, 2000.0, 540, 0, 0, 1]})
_ROT = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]
_EXTRINSIC = json.dumps({"rotation": _ROT, "translation": [[0.0], [1.0], [2.0]]})


@pytest.mark.parametrize(
    "intrinsic,extrinsic,bad,message",
    [
        (
            _K,
            json.dumps({"rotation": [[0.0] * 3] * 3, "translation": [[0.0], [1.0], [2.0]]}),
            "e.json",
            r"key 'rotation' is singular",
        ),
        (
            _K,
            '{"rotation": ' + json.dumps(_ROT) + ', "translation": [[0], [1], [2]], '
            '"translation": [[5], [5], [5]]}',
            "e.json",
            r"key 'translation' given twice",
        ),
        (
            '{"cam_K": [1,0,0,0,1,0,0,0,1], "cam_K": [2,0,0,0,2,0,0,0,1]}',
            _EXTRINSIC,
            "i.json",
            r"key 'cam_K' given twice",
        ),
        (json.dumps({"cam_K": [0.0] * 9}), _EXTRINSIC, "i.json", r"key 'cam_K' is singular"),
    ],
    ids=["zero-rotation", "duplicate-translation", "duplicate-cam_K", "zero-cam_K"],
)
def test_bad_dair_calibration_is_one_line(
    tmp_path: Path, intrinsic: str, extrinsic: str, bad: str, message: str
) -> None:
    i, e = _dair_pair(tmp_path, intrinsic=intrinsic, extrinsic=extrinsic)
    with pytest.raises(CodInputError, match=message) as info:
        Calibration.from_dair_json(intrinsic_path=i, extrinsic_path=e)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(tmp_path / bad))


def test_good_dair_calibration_still_reads(tmp_path: Path) -> None:
    i, e = _dair_pair(tmp_path, intrinsic=_K, extrinsic=_EXTRINSIC)
    calib = Calibration.from_dair_json(intrinsic_path=i, extrinsic_path=e)
    np.testing.assert_allclose(calib.rect_to_velo @ calib.velo_to_rect, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("kind", ["directory", "loop", "dangling", "fifo"])
def test_calibration_path_that_is_not_a_file(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "000042.txt"
    if kind == "directory":
        path.mkdir()
    elif kind == "loop":
        path.symlink_to(path)
    elif kind == "fifo":
        os.mkfifo(path)  # reading it would wait forever
    else:
        path.symlink_to(tmp_path / "missing.txt")
    with pytest.raises(CodInputError) as info:
        Calibration.from_kitti_file(path)
    assert "\n" not in str(info.value) and str(info.value).startswith(str(path))
