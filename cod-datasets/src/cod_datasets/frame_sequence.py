"""The lazy, indexable dataset every adapter returns: reads a frame's files on access.

After an adapter has read a frame, the common options apply in this order: calibration noise
(``calib_used``; the true calibration stays in ``calib``), the camera field-of-view crop of the
points (through ``calib_used``, as a deployed system would crop; a training switch crops through
``calib`` instead), then training augmentation.
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, overload

import numpy as np

from cod_core.geometry import CalibrationNoise, frame_seed, points_in_image
from cod_core.structures import Annotations, Frame
from cod_datasets.augmentation import AugmentationConfig, augment_frame


class FrameSequence(Sequence[Frame]):
    """A sequence of frames read on access. Subclasses implement :meth:`frame_ids` and :meth:`load`.

    Args:
        class_names: the training classes (labels index them).
        fov_only: keep only points that project into the image.
        calibration_noise: perturb ``calib_used`` per frame (seeded by the frame id).
        augment: training augmentation, or None.
    """

    def __init__(
        self,
        *,
        class_names: Sequence[str],
        fov_only: bool = False,
        calibration_noise: CalibrationNoise | None = None,
        augment: AugmentationConfig | None = None,
    ) -> None:
        self.class_names = tuple(class_names)
        self.fov_only = fov_only
        self.calibration_noise = calibration_noise
        self.augment = augment
        self.epoch = 0
        self.noise_per_epoch = False
        #: what the FOV crop projects through: "calib_used" (default) or "calib"
        self.crop_calibration = "calib_used"
        self._kept: dict[tuple[str, str], Frame] | None = None

    # ------------------------------------------------------------------ to implement
    @property
    @abstractmethod
    def frame_ids(self) -> list[str]:
        """The ids of the frames, in order."""

    @abstractmethod
    def load(self, frame_id: str) -> Frame:
        """Read one frame's files (no noise, crop or augmentation)."""

    @abstractmethod
    def load_annotations(self, frame_id: str) -> Annotations | None:
        """Read only one frame's labels (and what converting them needs), for statistics."""

    # ------------------------------------------------------------------ sequence protocol
    def __len__(self) -> int:
        return len(self.frame_ids)

    @overload
    def __getitem__(self, index: int) -> Frame: ...

    @overload
    def __getitem__(self, index: slice) -> list[Frame]: ...

    def __getitem__(self, index: int | slice) -> Frame | list[Frame]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"frame index {index} out of range for {n} frames")
        frame_id = self.frame_ids[index % n]
        if self._kept is None:
            return self.prepare(self.load(frame_id))
        if self.augment is None and not self.noise_per_epoch:
            # prepare() gives this frame the same noise and crop in every epoch: keep its result
            return self._kept_copy(
                ("prepared", frame_id), lambda: self.prepare(self.load(frame_id))
            )
        return self.prepare(self._kept_copy(("read", frame_id), lambda: self.load(frame_id)))

    def _kept_copy(self, key: tuple[str, str], make) -> Frame:
        frame = self._kept.get(key)
        if frame is None:
            frame = self._kept[key] = make()
        # a copy (2 ms for a KITTI frame, vs 30 ms to read one and 18 ms to crop it): what the
        # caller does to its arrays never reaches the kept frame
        return copy.deepcopy(frame)

    def set_epoch(self, epoch: int) -> None:
        """Draw different augmentations (and noise, with :meth:`draw_noise_per_epoch`) in each
        epoch (still reproducible)."""
        self.epoch = int(epoch)

    def keep_frames_in_memory(self) -> None:
        """Keep every frame once read and serve a copy of it after: for a set small enough to
        hold, which is otherwise read from disk once per epoch. Kept after noise and crop when
        those are the same in every epoch (no augmentation, no per-epoch noise), else as read.
        The memory is per process: a DataLoader worker keeps its own."""
        if self._kept is None:
            self._kept = {}

    def draw_noise_per_epoch(self) -> None:
        """Training augmentation: a new calibration-noise draw for each frame in each epoch
        (``CalibrationNoise.apply(..., draw=epoch)``), reproducible from the seed and the epoch.
        Without it each frame has one fixed draw, the same in every epoch (what evaluation uses)."""
        self.noise_per_epoch = True

    def crop_with_given_calibration(self) -> None:
        """Training switch: crop the points to the camera's view through ``calib`` (the files'
        calibration) instead of ``calib_used`` (the noisy one under calibration noise). The noise
        then changes only ``calib_used`` (what the fusion projects with), never the points, so a
        3D detector trains the same with and without noise. Evaluation keeps the default crop,
        through ``calib_used``, as a deployed system crops. Frames kept in memory are dropped."""
        self.crop_calibration = "calib"
        if self._kept:
            self._kept.clear()

    def prepare(self, frame: Frame) -> Frame:
        """Apply calibration noise, the FOV crop and augmentation to a loaded frame."""
        noisy = self.calibration_noise is not None and not self.calibration_noise.is_zero
        if noisy and frame.calib is not None:  # a frame without calibration has none to perturb
            draw = self.epoch if self.noise_per_epoch else None
            frame = replace(
                frame,
                calib_used=self.calibration_noise.apply(frame.calib, frame.frame_id, draw=draw),
            )
            meta = dict(frame.meta)
            meta["calibration_noise"] = self.calibration_noise.to_dict()
            frame = replace(frame, meta=meta)
        if self.fov_only and frame.image_size is not None:
            calib = frame.calib if self.crop_calibration == "calib" else frame.calib_used
            keep = points_in_image(frame.points, calib, frame.image_size)
            frame = replace(frame, points=frame.points[np.asarray(keep)])
        if self.augment is not None:
            rng = np.random.default_rng(
                [self.augment.seed, self.epoch, frame_seed(0, frame.frame_id)]
            )
            frame = augment_frame(frame, self.augment, rng)
        return frame

    def describe(self) -> dict[str, Any]:
        """A summary for logs and ``meta.json``."""
        return {
            "frames": len(self),
            "class_names": list(self.class_names),
            "fov_only": self.fov_only,
            "crop_calibration": self.crop_calibration,
            "calibration_noise": None
            if self.calibration_noise is None
            else self.calibration_noise.to_dict(),
            "augment": self.augment is not None,
            "noise_per_epoch": self.noise_per_epoch,
        }
