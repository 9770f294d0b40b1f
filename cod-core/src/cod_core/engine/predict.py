"""Prediction: a checkpoint's detections on a split, written as DESIGN.md's result layout.

``OUT/data/<id>.txt`` (16 columns; line ``i`` = object ``i``), ``OUT/image_only/<id>.txt``,
``OUT/label_2/<id>.txt`` (the frames' ground truth as KITTI labels, so that ``cod-eval`` reads
every dataset alike) and ``OUT/meta.json``. Everything is written into a hidden staging folder
first and moved into place at the end (:mod:`~cod_core.engine.publish`, journaled): a run that
fails or is killed leaves no partial result folder (only a hidden ``.predict-*`` folder, removed
by the next run, which first finishes a publish that was cut short).

Methods: ``cod`` (a ``cod`` checkpoint's consistent detections), ``projection`` (the 3D
detector's boxes projected through the used calibration) and ``matching`` (projected boxes
paired with a separate RT-DETR's boxes, ``image_checkpoint``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from cod_core.engine.checkpoint import CheckpointError, load_checkpoint, package_versions
from cod_core.engine.data import FrameOrder, batches, build_dataset, frame_loader
from cod_core.engine.distributed import inference_device
from cod_core.engine.evaluation import batch_frames
from cod_core.engine.models import input_size
from cod_core.engine.noise import parse_calibration_noise
from cod_core.engine.progress import progress_bar
from cod_core.engine.publish import (
    JOURNAL,
    STAGING_PREFIX,
    clean_stale_staging,
    holding,
    publish,
)
from cod_core.engine.result_files import (
    LABEL_DIR,
    check_results_folder,
    write_result_frame,
)
from cod_core.engine.threads import set_thread_pools
from cod_core.errors import CodInputError
from cod_core.kitti_objects import MAX_CAMERA_TILT, camera_tilt
from cod_eval import write_kitti_file
from cod_eval.atomic import atomic_write_text

__all__ = [
    "METHODS",
    "ImageDetectionCache",
    "MethodError",
    "predict",
    "predict_methods",
    "prediction_data_config",
]

METHODS = ("cod", "projection", "matching")
RECTIFIED_FRAME = "rectified camera of the dataset's own calibration"
GRAVITY_FRAME = (
    "gravity-aligned camera (origin at the camera, y down along gravity, z forward horizontal, "
    "x right; only the camera's yaw kept), for cameras tilted more than 2 degrees"
)


class MethodError(CodInputError):
    """A method that the given checkpoints cannot run."""


def _check_method(
    method: str, kind: str, image_kind: str | None, checkpoint: Path, image_checkpoint: Any
) -> None:
    if method not in METHODS:
        raise MethodError(f"unknown method {method!r}; methods: {', '.join(METHODS)}")
    if method == "cod" and kind != "cod":
        raise MethodError(
            f"method cod needs a cod checkpoint, this one is {kind!r} "
            "(use --method projection or matching for a LiDAR detector)",
            path=checkpoint,
        )
    if method in ("projection", "matching") and kind not in ("cod", "lidar"):
        raise MethodError(f"method {method} needs a 3D detector, this checkpoint is {kind!r}",
                          path=checkpoint)  # fmt: skip
    if method == "matching" and image_kind != "image":
        what = "no --image-checkpoint" if image_kind is None else f"a {image_kind!r} checkpoint"
        raise MethodError(f"method matching needs an image (RT-DETR) checkpoint, got {what}",
                          path=image_checkpoint or checkpoint)  # fmt: skip


class ImageDetectionCache:
    """A separate RT-DETR's detections per batch, kept across predictions in one process.

    The image-only detector reads only the images, which calibration noise does not touch: the
    ``matching`` predictions of one checkpoint under several noise settings share its detections
    instead of running it once per setting. Keys are the image checkpoint, the split's root and
    name, the input size and the batch's frame ids, so only the same batch of the same images
    hits; a hit returns the very detections the model gave for it.
    """

    def __init__(self) -> None:
        self._detections: dict[tuple, list] = {}
        self.hits = 0

    def get(self, key: tuple, compute: Callable[[], list]) -> list:
        """The detections stored under ``key``, or ``compute()`` stored there."""
        if key in self._detections:
            self.hits += 1
            return self._detections[key]
        detections = compute()
        self._detections[key] = detections
        return detections


class _Predictor:
    """Runs a set of methods of one checkpoint on a batch; returns ``{method: detections}``.

    The 3D detector runs once per batch for all methods: ``projection`` and ``matching`` take
    the same 3D detections, and beside ``cod`` on a ``cod`` checkpoint ``projection`` takes the
    fusion's own raw 3D detections (``ConsistencyOutput.detections3d``), the 3D branch's output.
    """

    def __init__(
        self,
        methods: tuple[str, ...],
        model: nn.Module,
        kind: str,
        image_model: nn.Module | None,
        *,
        image_cache: ImageDetectionCache | None = None,
        image_key: tuple = (),
        device: torch.device,
    ):
        self.methods, self.kind, self.image_model = methods, kind, image_model
        self.device = device  # the models' (moved by the caller); batches are moved here
        self.model = model
        self.detector = model if kind == "lidar" else model.detector3d
        self.image_cache, self.image_key = image_cache, image_key
        target = model if "cod" in methods else image_model if "matching" in methods else None
        self.input_size = None if target is None else input_size(target)

    def _image_detections(self, batch: Any) -> list:
        def compute() -> list:
            return self.image_model(batch).detections

        if self.image_cache is None:
            return compute()
        key = (*self.image_key, self.input_size, tuple(batch.frame_ids))
        return self.image_cache.get(key, compute)

    @torch.no_grad()
    def __call__(self, batch: Any) -> dict[str, list]:
        from cod_core.fusion import baselines

        batch.targets = None
        batch = batch.to(self.device)  # the result writers bring detections back to the CPU
        out: dict[str, list] = {}
        if "cod" in self.methods:
            fused = self.model(batch)
            out["cod"] = fused.detections
            detections3d = fused.detections3d
        else:
            detections3d = self.detector(batch).detections
        if "projection" in self.methods:
            out["projection"] = baselines.projection(detections3d, batch)
        if "matching" in self.methods:
            detections2d = self._image_detections(batch)
            out["matching"] = baselines.matching(detections3d, detections2d, batch)
        return out


def _meta(**fields: Any) -> str:
    return json.dumps(fields, indent=2, default=str) + "\n"


def prediction_data_config(
    config: Mapping[str, Any],
    *,
    data_root: str | Path | None = None,
    dataset: str | None = None,
) -> dict[str, Any]:
    """A deep copy of a checkpoint's run ``config`` whose ``data`` reads ``dataset`` under
    ``data_root`` (each None: the checkpoint's own); another dataset drops the checkpoint's
    ``data.options``, which are its dataset's."""
    data_config = json.loads(json.dumps(config))
    if dataset is not None and dataset != data_config["data"]["dataset"]:
        data_config["data"]["dataset"] = dataset
        data_config["data"]["options"] = {}
    if data_root is not None:  # absolute, as a loaded config's (meta.json records it)
        data_config["data"]["root"] = os.path.abspath(os.path.expanduser(str(data_root)))
    return data_config


def predict(
    *,
    checkpoint: str | Path,
    out_dir: str | Path,
    method: str = "cod",
    split: str = "val",
    data_root: str | Path | None = None,
    dataset: str | None = None,
    image_checkpoint: str | Path | None = None,
    calib_noise: str | Mapping[str, Any] | None = None,
    seed: int = 0,
    progress: bool = True,
    batch_size: int | None = None,
    num_workers: int | None = None,
    device: str | None = None,
) -> Path:
    """Write the result layout of ``method`` on ``split`` to ``out_dir``; returns ``out_dir``.

    ``dataset``/``data_root`` default to the checkpoint config's; ``calib_noise`` (None = none)
    is any spec :func:`~cod_core.engine.noise.parse_calibration_noise` takes, seeded by ``seed``.
    ``device`` (``auto``, ``cpu``, ``cuda``; None: ``auto``) is where the models run: ``auto``
    is the first CUDA GPU when there is one.

    Raises:
        CodInputError: bad checkpoint (CheckpointError), method (MethodError), dataset root or
            split, or a frame that fails to load (FrameLoadError, naming it).
    """
    written = predict_methods(
        checkpoint=checkpoint,
        out_dirs={method: out_dir},
        split=split,
        data_root=data_root,
        dataset=dataset,
        image_checkpoint=image_checkpoint,
        calib_noise=calib_noise,
        seed=seed,
        progress=progress,
        batch_size=batch_size,
        num_workers=num_workers,
        device=device,
    )
    return written[method]


def predict_methods(
    *,
    checkpoint: str | Path,
    out_dirs: Mapping[str, str | Path],
    split: str = "val",
    data_root: str | Path | None = None,
    dataset: str | None = None,
    image_checkpoint: str | Path | None = None,
    calib_noise: str | Mapping[str, Any] | None = None,
    seed: int = 0,
    progress: bool = True,
    batch_size: int | None = None,
    num_workers: int | None = None,
    image_cache: ImageDetectionCache | None = None,
    device: str | None = None,
) -> dict[str, Path]:
    """:func:`predict` of several methods of one checkpoint in one pass over the frames.

    ``out_dirs`` maps each method to its result folder. Each frame is loaded once and the 3D
    detector runs once per batch for every method (see :class:`_Predictor`); each folder gets
    exactly what :func:`predict` of its method alone writes. ``cod`` and ``matching`` read the
    images at different models' input sizes, so they cannot share a pass. ``image_cache``
    shares the separate RT-DETR's detections with other calls in this process
    (:class:`ImageDetectionCache`). Returns ``{method: out_dir}``.

    Raises:
        CodInputError: as :func:`predict`; MethodError also for ``cod`` with ``matching``.
    """
    checkpoint = Path(checkpoint)
    folders = {m: Path(d) for m, d in out_dirs.items()}
    if not folders:
        raise MethodError("predict_methods needs at least one method")
    methods = tuple(m for m in METHODS if m in folders) + tuple(
        m for m in folders if m not in METHODS
    )
    if "cod" in folders and "matching" in folders:
        raise MethodError("methods cod and matching read images at different input sizes; "
                          "predict them in two passes")  # fmt: skip
    for folder in folders.values():  # before any work: a folder we must not write fails at once
        check_results_folder(folder)
    model, config = load_checkpoint(checkpoint)
    kind = config["model"]["kind"]
    image_model, image_kind, image_config = None, None, None
    if image_checkpoint is not None:
        image_model, image_config = load_checkpoint(image_checkpoint)
        image_kind = image_config["model"]["kind"]
        if tuple(image_config["model"]["class_names"]) != tuple(config["model"]["class_names"]):
            raise CheckpointError(
                f"image checkpoint classes {image_config['model']['class_names']} differ from "
                f"{config['model']['class_names']}",
                path=image_checkpoint,
            )
    for method in methods:
        _check_method(method, kind, image_kind, checkpoint, image_checkpoint)
    set_thread_pools(config["runtime"]["threads"])
    torch_device = inference_device(device or "auto")  # where it runs now, not where it trained
    model.to(torch_device)
    if image_model is not None:
        image_model.to(torch_device)
    data_config = prediction_data_config(config, data_root=data_root, dataset=dataset)
    noise = parse_calibration_noise(calib_noise, seed=seed)
    frames = build_dataset(data_config, split, train=False, calibration_noise=noise, seed=seed)
    image_key = ()
    if image_checkpoint is not None:
        image_key = (str(Path(image_checkpoint).resolve()), str(data_config["data"]["root"]), split,
                     str(torch_device))  # fmt: skip
    predictor = _Predictor(methods, model, kind, image_model, image_cache=image_cache,
                           image_key=image_key, device=torch_device)  # fmt: skip
    class_names = tuple(config["model"]["class_names"])
    loader = frame_loader(
        frames,
        batch_size=batch_size or config["optimization"]["batch_size"],
        input_size=predictor.input_size,
        order=FrameOrder(len(frames), shuffle=False, seed=0),
        num_workers=config["runtime"]["num_workers"] if num_workers is None else num_workers,
        with_ground_truth=True,
    )
    with holding(list(folders.values())):  # one prediction per folder at a time
        stagings = {}
        for method, out_dir in folders.items():
            out_dir.mkdir(parents=True, exist_ok=True)
            clean_stale_staging(out_dir)
            stagings[method] = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir))
        started = time.time()
        tilted = False
        try:
            with progress_bar(progress) as bar:
                task = bar.add_task(f"predict {', '.join(methods)}", total=len(frames), info="")
                for batch, ground_truth in batches(loader):
                    detections = predictor(batch)
                    tilted |= any(c is not None and camera_tilt(c) > MAX_CAMERA_TILT
                                  for c in batch.calib)  # fmt: skip
                    frames_of_batch = batch_frames(batch)
                    for method, staging in stagings.items():
                        for frame, det, gt in zip(
                            frames_of_batch, detections[method], ground_truth
                        ):
                            write_result_frame(staging, frame, det, class_names)
                            if gt is not None:
                                write_kitti_file(staging / LABEL_DIR / f"{frame.frame_id}.txt", gt)
                    bar.update(task, advance=len(batch))
            data = data_config["data"]
            seconds = round(time.time() - started, 3)
            for method, staging in stagings.items():
                uses_image = method == "matching" and image_checkpoint is not None
                atomic_write_text(
                    staging / "meta.json",
                    _meta(
                        method=method,
                        kind=kind,
                        detector=config["model"]["detector"],
                        preset=config["model"]["preset"],
                        class_names=list(class_names),
                        checkpoint=str(checkpoint.resolve()),
                        image_checkpoint=str(Path(image_checkpoint).resolve())
                        if uses_image
                        else None,
                        image_preset=image_config["model"]["preset"] if uses_image else None,
                        calibration_noise=None if noise is None else noise.to_dict(),
                        seed=seed,
                        dataset=data["dataset"],
                        data_root=str(data["root"]),
                        split=split,
                        frames=len(frames),
                        camera_frame=GRAVITY_FRAME if tilted else RECTIFIED_FRAME,
                        ground_truth=LABEL_DIR if (staging / LABEL_DIR).is_dir() else None,
                        seconds=seconds,
                        device=str(torch_device),
                        pass_shared_with=[m for m in methods if m != method],
                        versions=package_versions(),
                        config=config,
                    ),
                )
            for method, staging in stagings.items():
                publish(staging, folders[method])
        finally:
            for staging in stagings.values():
                if not (staging.parent / JOURNAL).exists():  # else the next prediction finishes it
                    shutil.rmtree(staging, ignore_errors=True)
    return folders
