"""The KITTI 3D object adapter (``kitti``).

Layout::

    ROOT/training/{velodyne/*.bin, image_2/*.png, calib/*.txt, label_2/*.txt}
    ROOT/testing/{velodyne, image_2, calib}
    ROOT/ImageSets/{train,val,trainval,test}.txt   (optional; else every frame of the folder,
                                                    each with all its files: read_split_ids)

Frames come with LiDAR-frame boxes (``cod_core.geometry.camera_to_lidar_boxes``) and every
labelled object: training classes indexed, other types (Van, Person_sitting, ...) kept with
``IGNORE_LABEL`` for evaluation, DontCare lines as regions.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cod_core.errors import CodInputError
from cod_core.geometry import Calibration, CalibrationNoise
from cod_core.structures import Annotations, Frame
from cod_datasets.augmentation import AugmentationConfig
from cod_datasets.fileio import (
    dataset_root,
    image_size_from_header,
    read_id_list,
    read_image_rgb,
    read_velodyne_bin,
    regular_file,
)
from cod_datasets.frame_lists import frames_from_folders, parent_hint
from cod_datasets.frame_sequence import FrameSequence
from cod_datasets.labels import DEFAULT_CLASSES, annotations_from_rows, read_kitti_label

SPLIT_FOLDERS = {
    "train": "training",
    "val": "training",
    "trainval": "training",
    "all": "training",
    "test": "testing",
}


def split_folder(split: str) -> str:
    """``training`` or ``testing``: the folder that holds ``split``'s frames."""
    return SPLIT_FOLDERS.get(split, "training")


def read_split_ids(
    root: Path, split: str, folder: Path, *, labels: bool = True, images: bool = True
) -> list[str]:
    """Frame ids of ``split``: ``ImageSets/{split}.txt`` when present, else every frame found.

    ``all`` is every frame of the folder, whatever ImageSets lists.

    Without a split list, the frames are every id found in the folders the reader reads:
    ``velodyne/*.bin`` and ``calib/*.txt``, ``label_2/*.txt`` when ``labels``, ``image_2/*.png``
    when ``images``. A frame that lacks one of those files is an error naming the missing file
    (:func:`~cod_datasets.frame_lists.frames_from_folders`), not a frame left out: a root that
    a user passes is meant to be read whole, and a frame left out silently would take its labels
    with it (evaluation would count fewer objects and say nothing). To read fewer frames, list
    them in ``ImageSets/{split}.txt``. Hidden files (``._000001.bin``) are no frames.
    """
    listing = root / "ImageSets" / f"{split}.txt"
    if split != "all" and os.path.lexists(listing):
        return read_id_list(listing)
    if split != "all" and (root / "ImageSets").is_dir():
        known = sorted(p.stem for p in (root / "ImageSets").glob("*.txt"))
        raise CodInputError(
            f"no split {split!r} (ImageSets has: {', '.join(known) or 'nothing'})", path=listing
        )
    velodyne = folder / "velodyne"
    if not velodyne.is_dir():
        hint = parent_hint(root)
        if hint:
            raise CodInputError(hint, path=root)
        raise CodInputError(
            "no velodyne folder (is this a KITTI object dataset root?)", path=velodyne
        )
    parts = {"point cloud": (velodyne, ".bin"), "calibration": (folder / "calib", ".txt")}
    if labels:
        parts["label"] = (folder / "label_2", ".txt")
    if images:
        parts["image"] = (folder / "image_2", ".png")
    return frames_from_folders(parts, base=folder)


class KittiDataset(FrameSequence):
    """KITTI frames of one split, read on access.

    Args:
        root: dataset root (holds ``training/`` and/or ``testing/``).
        split: ``train``, ``val``, ``trainval``, ``test`` or any ``ImageSets`` name.
        lidar_only: do not read images (the image size still comes from the PNG header).
        labels: read ``label_2`` (default: for every split but ``test``).
        fov_only: keep only the points that project into the image. Default False: the whole
            360° sweep, as the files hold it. KITTI labels (and those of the synthetic
            generator, which labels only objects seen inside the image) exist only in the
            camera's view, so a detector trained on the full sweep learns that objects behind
            or beside the car are background; train and evaluate with ``fov_only=True``, as
            OpenPCDet's KITTI configs crop to the camera's view (issue 12 asks the same of the
            engine's configs).
        Other options: see :class:`~cod_datasets.frame_sequence.FrameSequence`.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str = "train",
        *,
        class_names: Sequence[str] = DEFAULT_CLASSES,
        fov_only: bool = False,
        calibration_noise: CalibrationNoise | None = None,
        lidar_only: bool = False,
        augment: AugmentationConfig | None = None,
        labels: bool | None = None,
    ) -> None:
        super().__init__(
            class_names=class_names,
            fov_only=fov_only,
            calibration_noise=calibration_noise,
            augment=augment,
        )
        self.root = dataset_root(root)
        self.split = split
        self.folder = self.root / split_folder(split)
        self.lidar_only = lidar_only
        self.with_labels = (split != "test") if labels is None else labels
        self._ids = read_split_ids(
            self.root, split, self.folder, labels=self.with_labels, images=not lidar_only
        )

    @property
    def frame_ids(self) -> list[str]:
        return self._ids

    def paths(self, frame_id: str) -> dict[str, Path]:
        """The files of one frame."""
        f = self.folder
        return {
            "velodyne": f / "velodyne" / f"{frame_id}.bin",
            "image": f / "image_2" / f"{frame_id}.png",
            "calib": f / "calib" / f"{frame_id}.txt",
            "label": f / "label_2" / f"{frame_id}.txt",
        }

    def load(self, frame_id: str) -> Frame:
        paths = self.paths(frame_id)
        points = read_velodyne_bin(paths["velodyne"])
        image = None
        if self.lidar_only:
            size = image_size_from_header(paths["image"]) if paths["image"].is_file() else None
        else:
            image = read_image_rgb(paths["image"])
            size = image.shape[:2]
        calib = Calibration.from_kitti_file(
            regular_file(paths["calib"], "calibration"), image_size=size
        )
        annotations = None
        if self.with_labels:
            annotations = annotations_from_rows(
                read_kitti_label(regular_file(paths["label"], "label")), calib, self.class_names
            )
        meta: dict[str, Any] = {
            "dataset": "kitti",
            "split": self.split,
            "paths": {k: str(v) for k, v in paths.items()},
        }
        return Frame(
            frame_id=frame_id,
            points=points,
            image=image,
            calib=calib,
            annotations=annotations,
            meta=meta,
        )

    def load_annotations(self, frame_id: str) -> Annotations | None:
        if not self.with_labels:
            return None
        paths = self.paths(frame_id)
        calib = Calibration.from_kitti_file(regular_file(paths["calib"], "calibration"))
        label = read_kitti_label(regular_file(paths["label"], "label"))
        return annotations_from_rows(label, calib, self.class_names)


def build_kitti(root: str | os.PathLike[str], split: str = "train", **options: Any) -> KittiDataset:
    """The ``kitti`` dataset builder registered with the plugin system."""
    return KittiDataset(root, split, **options)
