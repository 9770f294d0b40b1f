"""The training and prediction engine of COD (DESIGN.md "Engine and runs").

- :func:`load_run_config` ``(base_or_path="tiny", *, overrides=()) -> dict`` — run configs as
  TOML data (built-ins ``tiny`` and ``kitti``, ``base =`` inheritance, ``a.b=v`` overrides;
  unknown keys raise :class:`ConfigError`).
- :func:`build_model` ``(config) -> nn.Module`` — ConsistencyDetector, Detector3D or RT-DETR.
- :func:`train` ``(config, *, out_dir, resume=False, progress=True) -> TrainResult``.
- :func:`load_checkpoint` ``(path) -> (model, config)``.
- :func:`predict` ``(*, checkpoint, out_dir, method="cod", ...) -> Path`` — the result layout.
- :func:`predict_methods` ``(*, checkpoint, out_dirs={method: dir}, ...) -> dict`` — several
  methods of one checkpoint in one pass over the frames (the same files as one ``predict`` each).
- :func:`write_result_frame` ``(out_dir, frame, detections, class_names)`` — the one writer of
  result files.
"""

from cod_core.engine.checkpoint import CheckpointError, load_checkpoint
from cod_core.engine.config import ConfigError, dump_toml, load_run_config
from cod_core.engine.data import FrameLoadError
from cod_core.engine.models import build_model, model_identity
from cod_core.engine.noise import NOISE_PRESETS, parse_calibration_noise
from cod_core.engine.predict import (
    METHODS,
    ImageDetectionCache,
    MethodError,
    predict,
    predict_methods,
)
from cod_core.engine.result_files import write_label_frame, write_result_frame
from cod_core.engine.trainer import TrainResult, train

__all__ = [
    "METHODS",
    "NOISE_PRESETS",
    "CheckpointError",
    "ConfigError",
    "FrameLoadError",
    "ImageDetectionCache",
    "MethodError",
    "TrainResult",
    "build_model",
    "dump_toml",
    "load_checkpoint",
    "load_run_config",
    "model_identity",
    "parse_calibration_noise",
    "predict",
    "predict_methods",
    "train",
    "write_label_frame",
    "write_result_frame",
]
