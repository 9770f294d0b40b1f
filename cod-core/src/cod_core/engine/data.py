"""Datasets and loaders of a run: the lazy dataset of a split, a DataLoader over it whose
workers collate frames into a :class:`~cod_core.structures.Batch` at the model's input size
(points stay per-sample lists), and the seeded, shardable order of its frames."""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from cod_core.engine.class_balance import class_balanced_order
from cod_core.engine.noise import parse_calibration_noise
from cod_core.engine.threads import set_thread_pools
from cod_core.errors import CodInputError
from cod_core.kitti_objects import as_written, frame_to_kitti
from cod_core.structures import Batch, Frame, collate

__all__ = [
    "FrameLoadError",
    "FrameOrder",
    "FramesForLoader",
    "LoadFailure",
    "batches",
    "build_dataset",
    "frame_loader",
]


class FrameLoadError(CodInputError):
    """A frame of the dataset that could not be read (the message names it)."""


def build_dataset(
    config: Mapping[str, Any],
    split: str,
    *,
    train: bool,
    calibration_noise: Any = "config",
    seed: int | None = None,
) -> Sequence[Frame]:
    """The lazy dataset of ``split`` as ``config["data"]`` describes it.

    ``calibration_noise``: ``"config"`` (the config's ``data.calibration_noise``) or any spec
    :func:`~cod_core.engine.noise.parse_calibration_noise` takes; seeded with ``seed`` (default
    the config's seed). Augmentation only when ``train`` and ``data.augment``; when ``train``,
    also a new noise draw per epoch (``data.noise_per_epoch``), the frames kept in memory
    (``data.cache_frames``) and, with ``data.train_crop = "given"``, the crop to the camera's view
    through the files' calibration (calibration noise then reaches only what the fusion projects,
    and a detector trains the same with and without it), where the dataset offers them (a
    ``FrameSequence`` does). Evaluation always crops with the calibration it uses.
    """
    from cod_core.plugins import get_dataset

    data = config["data"]
    if not data["root"]:
        raise CodInputError("data.root is not set (cod train --data-root DIR)")
    seed = int(config["seed"] if seed is None else seed)
    spec = data["calibration_noise"] if calibration_noise == "config" else calibration_noise
    options: dict[str, Any] = {
        "class_names": tuple(config["model"]["class_names"]),
        "fov_only": data["fov_only"],
        "calibration_noise": parse_calibration_noise(spec, seed=seed),
    }
    if train and data["augment"]:
        from cod_datasets.augmentation import AugmentationConfig

        options["augment"] = AugmentationConfig(seed=seed)
    options.update(data["options"])
    try:
        dataset = get_dataset(data["dataset"]).build(data["root"], split, **options)
    except TypeError as err:  # an option the adapter does not take (data.options)
        raise CodInputError(
            f"dataset {data['dataset']!r} rejects the options {sorted(data['options'])}: {err}"
        ) from None
    except (CodInputError, OSError):
        raise
    except Exception as err:  # an adapter's own failure: one line naming it (COD_DEBUG=1:
        if os.environ.get("COD_DEBUG"):  # the traceback)
            raise
        raise CodInputError(
            f"dataset {data['dataset']!r}{_plugin_of(data['dataset'])} failed to open split "
            f"{split!r}: {type(err).__name__}: {err}",
            path=data["root"],
        ) from None
    if not hasattr(dataset, "__len__") or not hasattr(dataset, "__getitem__"):
        raise CodInputError(
            f"dataset {data['dataset']!r}{_plugin_of(data['dataset'])} built a "
            f"{type(dataset).__name__}, not a sequence of frames",
            path=data["root"],
        )
    if len(dataset) == 0:
        raise CodInputError(f"split {split!r} holds no frames", path=data["root"])
    if train and data["noise_per_epoch"] and hasattr(dataset, "draw_noise_per_epoch"):
        dataset.draw_noise_per_epoch()
    if train and data["train_crop"] == "given" and data["fov_only"]:
        if not hasattr(dataset, "crop_with_given_calibration"):  # never a silent noisy crop
            raise CodInputError(
                f"dataset {data['dataset']!r} cannot crop its training points through the files' "
                'calibration (data.train_crop = "given"); use "noisy"'
            )
        dataset.crop_with_given_calibration()
    if train and data["cache_frames"] and hasattr(dataset, "keep_frames_in_memory"):
        dataset.keep_frames_in_memory()
    return dataset


def _plugin_of(name: str) -> str:
    """``" (plugin NAME)"`` when a plugin, not cod-datasets, registered the dataset adapter."""
    from cod_core.plugins import get_dataset

    plugin = get_dataset(name).plugin
    return f" (plugin {plugin})" if plugin and plugin != "cod-datasets" else ""


class LoadFailure:
    """What a worker returns for a frame that failed to load (raised in the main process by
    :func:`batches`, so the message stays one line instead of a worker traceback)."""

    def __init__(self, message: str) -> None:
        self.message = message


class FramesForLoader(Dataset):
    """A dataset whose items are frames; a frame that fails to load becomes a
    :class:`LoadFailure` naming it."""

    def __init__(self, frames: Sequence[Frame]) -> None:
        self.frames = frames

    def __len__(self) -> int:
        return len(self.frames)

    def frame_id(self, index: int) -> str:
        ids = getattr(self.frames, "frame_ids", None)
        return str(ids[index]) if ids is not None else f"#{index}"

    def __getitem__(self, index: int) -> Frame | LoadFailure:
        try:
            return self.frames[index]
        except Exception as err:  # any reader error becomes one line
            message = str(err).splitlines()[0] if str(err) else type(err).__name__
            return LoadFailure(f"frame {self.frame_id(index)} failed to load: {message}")

    def set_epoch(self, epoch: int) -> None:
        if hasattr(self.frames, "set_epoch"):
            self.frames.set_epoch(epoch)


class CollateFrames:
    """Frames → ``Batch`` at ``input_size``; with ``with_ground_truth`` also each frame's
    ground truth as KITTI objects (as its label file reads; None for an unlabelled frame)."""

    def __init__(self, input_size: tuple[int, int] | None, *, with_ground_truth: bool = False):
        self.input_size = input_size
        self.with_ground_truth = with_ground_truth

    def __call__(self, frames: list[Frame]) -> Batch | tuple[Batch, list] | LoadFailure:
        for frame in frames:
            if isinstance(frame, LoadFailure):
                return frame
        batch = collate(frames, self.input_size)
        if not self.with_ground_truth:
            return batch
        return batch, [
            None if f.annotations is None else as_written(frame_to_kitti(f)) for f in frames
        ]


class FrameOrder(Sampler[int]):
    """The frame order of one epoch: a permutation seeded by ``(seed, epoch)`` (or the plain
    order), this rank's every ``world``-th index, minus the first ``skip`` (for a resumed epoch).

    Unlike ``DistributedSampler`` it never repeats frames to even out the shards; with
    ``drop_uneven`` (training) every rank gets the same number of frames so that all ranks step
    together. With ``frame_classes`` (each frame's class indices, ``data.class_balanced``) a
    shuffled epoch is the class-balanced draw of
    :func:`~cod_core.engine.class_balance.class_balanced_order` instead of a permutation.
    """

    def __init__(
        self,
        n: int,
        *,
        shuffle: bool,
        seed: int,
        rank: int = 0,
        world: int = 1,
        drop_uneven: bool = False,
        frame_classes: Sequence[frozenset[int]] | None = None,
    ) -> None:
        if frame_classes is not None and len(frame_classes) != n:
            raise ValueError(f"frame_classes has {len(frame_classes)} entries for {n} frames")
        self.n, self.shuffle, self.seed = n, shuffle, seed
        self.frame_classes = frame_classes
        self.rank, self.world, self.drop_uneven = rank, world, drop_uneven
        self.epoch = 0
        self.skip = 0

    def set_epoch(self, epoch: int, *, skip: int = 0) -> None:
        self.epoch, self.skip = int(epoch), int(skip)

    def indices(self) -> list[int]:
        if self.shuffle:
            generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
            if self.frame_classes is not None:
                order = class_balanced_order(self.frame_classes, generator=generator)
            else:
                order = torch.randperm(self.n, generator=generator).tolist()
        else:
            order = list(range(self.n))
        if self.drop_uneven:
            order = order[: len(order) - len(order) % self.world]
        return order[self.rank :: self.world][self.skip :]

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices())

    def __len__(self) -> int:
        return len(self.indices())


def batches(loader: DataLoader) -> Iterator[Any]:
    """The loader's batches; a frame that failed to load raises :class:`FrameLoadError`."""
    for item in loader:
        if isinstance(item, LoadFailure):
            raise FrameLoadError(item.message)
        yield item


def _worker_init(_worker_id: int) -> None:
    set_thread_pools(1)
    np.random.seed(torch.initial_seed() % 2**32)


def frame_loader(
    frames: Sequence[Frame],
    *,
    batch_size: int,
    input_size: tuple[int, int] | None,
    order: FrameOrder,
    num_workers: int,
    with_ground_truth: bool = False,
    seed: int = 0,
) -> DataLoader:
    """A DataLoader of batches of ``frames`` in ``order`` (its workers load and collate)."""
    return DataLoader(
        FramesForLoader(frames),
        batch_size=batch_size,
        sampler=order,
        num_workers=num_workers,
        collate_fn=CollateFrames(input_size, with_ground_truth=with_ground_truth),
        worker_init_fn=_worker_init if num_workers else None,
        generator=torch.Generator().manual_seed(seed),
        persistent_workers=False,
        prefetch_factor=2 if num_workers else None,
    )
