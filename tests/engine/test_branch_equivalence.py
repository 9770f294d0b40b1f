"""COD's 3D branch is the detector trained alone on the same frames: its LiDAR queries are
detached, so the image losses never reach it, and calibration noise reaches it only through the
crop of the points to the camera's view. So a ``lidar`` training of a COD config (the same
seed, noise and steps) holds COD's 3D-branch weights bit for bit — the README's cheap way to
study the 3D branch alone under many seeds (half a COD step's cost)."""

from __future__ import annotations

import torch

from cod_core.benchmark.branch_weights import compare_branch
from cod_core.engine import train


def _weights(result) -> dict[str, torch.Tensor]:
    return torch.load(result.last_checkpoint, map_location="cpu", weights_only=False)["model"]


def test_a_lidar_training_of_the_cod_config_holds_the_cod_3d_branch(run_config, tmp_path):
    # on a CPU (one thread): bit-equal weights are a property of a deterministic device
    common = ('data.calibration_noise="paper"', "optimization.max_steps=4", "seed=3",
              'runtime.device="cpu"')  # fmt: skip
    cod = _weights(train(run_config(*common, kind="cod"), out_dir=tmp_path / "cod", progress=False))
    alone = _weights(
        train(run_config(*common, kind="lidar"), out_dir=tmp_path / "lidar", progress=False)
    )
    same = compare_branch(cod, alone)
    assert same["missing"] == [] and same["tensors"] > 50
    assert same["equal"] == same["tensors"] and same["max_abs_difference"] == 0.0

    # and the comparison can fail: the noise-free crop trains the same detector otherwise
    clean = run_config(*common, 'data.calibration_noise="none"', kind="lidar")
    other = compare_branch(cod, _weights(train(clean, out_dir=tmp_path / "clean", progress=False)))
    assert other["equal"] < other["tensors"] and other["max_abs_difference"] > 0.0


def test_with_the_given_crop_cod_trained_with_noise_holds_the_detector_alone_weights(
    run_config, tmp_path
):
    """``data.train_crop = "given"`` (``cod run --train-crop given``): the noise no longer moves
    the crop, so a COD trained with noise holds the weights of the detector trained without."""
    common = ("optimization.max_steps=4", "seed=3", 'runtime.device="cpu"')
    given = ('data.calibration_noise="paper"', 'data.train_crop="given"', *common)
    cod = _weights(train(run_config(*given, kind="cod"), out_dir=tmp_path / "cod", progress=False))
    clean = run_config('data.calibration_noise="none"', *common, kind="lidar")
    same = compare_branch(cod, _weights(train(clean, out_dir=tmp_path / "clean", progress=False)))
    assert same["missing"] == [] and same["tensors"] > 50
    assert same["equal"] == same["tensors"] and same["max_abs_difference"] == 0.0
    # the default crop through the noisy calibration trains another detector
    noisy = run_config('data.calibration_noise="paper"', *common, kind="lidar")
    other = compare_branch(cod, _weights(train(noisy, out_dir=tmp_path / "noisy", progress=False)))
    assert other["equal"] < other["tensors"] and other["max_abs_difference"] > 0.0
