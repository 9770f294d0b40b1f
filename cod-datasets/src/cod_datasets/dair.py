"""The DAIR-V2X-I adapter (``dair-v2x-i``): the single-infrastructure-side layout.

Layout::

    ROOT/data_info.json                            (optional: else every frame found)
    ROOT/image/{id}.jpg
    ROOT/velodyne/{id}.pcd                         (virtual-LiDAR frame; ascii, binary or LZF)
    ROOT/calib/camera_intrinsic/{id}.json          (cam_K)
    ROOT/calib/virtuallidar_to_camera/{id}.json    (rotation, translation)
    ROOT/label/virtuallidar/{id}.json              (boxes fitted to the point cloud)
    ROOT/split_data.json or ImageSets/{split}.txt  (optional split lists)

Labels: ``3d_location`` is the box centre, ``3d_dimensions`` h/w/l with ``l`` along the heading
and ``rotation`` the yaw about z in the virtual-LiDAR frame, so a box is
``(x, y, z, l, w, h, rotation)`` as it stands. The official converter's length/width swap and
yaw negation (DAIR-V2X issues #60, #126) are *not* repeated. Values may be strings.

Classes: by default merged as the dataset's converter does (Car, Truck, Van, Bus → Car; Cyclist,
Motorcyclist, Tricyclist → Cyclist; Pedestrian); ``class_merge=False`` keeps all ten types.
The source types are kept in ``frame.meta["source_types"]``. ``truncated_state`` (0 none, 1/2
truncated) becomes truncation 0.0 / 1.0, which KITTI's difficulty levels treat exactly as the
converter's raw 0/1/2 column; ``occluded_state`` 0/1/2 is the KITTI occlusion level.

2D boxes are the annotators' ``2d_box`` of the label file (DAIR ships the camera annotation's
2D box in both label files). An object without one gets its projected 3D box when the frame has
a calibration and a known image size. Otherwise its 2D box is unknown: the row of ``boxes2d``
is ``(0, 0, 0, 0)`` and ``frame.meta["boxes2d_known"][i]`` is False (True for every other row).

A LiDAR-only frame (``lidar_only=True``) of a dataset that ships no calibration files gets
``calib=None``: points and LiDAR-frame boxes need none, nothing can be projected, and ``alpha``
keeps the label file's value instead of being recomputed from the box.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cod_core.errors import CodInputError
from cod_core.geometry import (
    Calibration,
    CalibrationNoise,
    boxes3d_to_boxes2d,
    lidar_to_camera_boxes,
    observation_angle,
)
from cod_core.structures import Annotations, Frame
from cod_datasets.augmentation import AugmentationConfig
from cod_datasets.dair_files import (
    CLASS_MERGE,
    DAIR_CLASSES,
    parse_dair_label,
    read_dair_json,
    read_split_lists,
)
from cod_datasets.fileio import (
    dataset_root,
    frame_key,
    image_size_from_header,
    read_id_list,
    read_image_rgb,
)
from cod_datasets.frame_lists import frames_from_folders, parent_hint
from cod_datasets.frame_sequence import FrameSequence
from cod_datasets.labels import DEFAULT_CLASSES, class_labels
from cod_datasets.pcd import read_pcd


class DairV2XIDataset(FrameSequence):
    """DAIR-V2X-I frames of one split, read on access.

    Args:
        root: the ``single-infrastructure-side`` folder (or an ``infrastructure-side`` one).
        split: a name in ``split_data.json`` / ``ImageSets``, or ``all``; without split lists
            every frame belongs to every split.
        class_merge: merge types as the official converter does (default) or keep all ten.
        lidar_only: do not read images; a frame without calibration files (neither the
            intrinsic nor the extrinsic one) gets ``calib=None``.
        use_true_calibration: read ``calib/virtuallidar_to_camera_true`` when present (the
            synthetic generator writes the exact extrinsic there).
        drop_invalid_points: drop NaN points of organized PCDs instead of raising.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str = "train",
        *,
        class_names: Sequence[str] | None = None,
        class_merge: bool = True,
        fov_only: bool = False,
        calibration_noise: CalibrationNoise | None = None,
        lidar_only: bool = False,
        augment: AugmentationConfig | None = None,
        use_true_calibration: bool = False,
        drop_invalid_points: bool = False,
    ) -> None:
        names = (
            class_names
            if class_names is not None
            else (DEFAULT_CLASSES if class_merge else DAIR_CLASSES)
        )
        super().__init__(
            class_names=names,
            fov_only=fov_only,
            calibration_noise=calibration_noise,
            augment=augment,
        )
        self.root = dataset_root(root)
        self.split, self.class_merge, self.lidar_only = split, class_merge, lidar_only
        self.use_true_calibration, self.drop_invalid_points = (
            use_true_calibration,
            drop_invalid_points,
        )
        self._entries = self._read_index()
        self._ids = self._split_ids(sorted(self._entries))

    def _read_index(self) -> dict[str, dict[str, str]]:
        """The frames of ``data_info.json``, or without it every frame found in the folders.

        Found in the folders: every id of ``velodyne/*.pcd``, ``label/virtuallidar/*.json``
        (but for ``test``), and unless ``lidar_only`` of ``image/*.jpg`` and both calibration
        folders. Without split lists a frame that lacks one of those files is an error naming
        it, never a frame left out (as for KITTI: :func:`cod_datasets.kitti.read_split_ids`);
        with split lists (``split_data.json``, ``ImageSets/``) the frames are those with a
        point cloud, and a listed frame's other files are read (or missed, naming the file)
        when it loads: a test frame without a label does not stop the train split.
        """
        info_path = self.root / "data_info.json"
        if not os.path.lexists(info_path):
            return {i: {} for i in self._frames_found()}
        data = read_dair_json(info_path, "data_info")
        if not isinstance(data, list):
            raise CodInputError("expected a JSON list of frames", path=info_path)
        entries: dict[str, dict[str, str]] = {}
        first: dict[str, int] = {}
        for i, entry in enumerate(data):
            if not isinstance(entry, dict) or "pointcloud_path" not in entry:
                raise CodInputError(f"entry {i} lacks 'pointcloud_path'", path=info_path)
            bad = [k for k, v in entry.items() if k.endswith("_path") and not isinstance(v, str)]
            if bad:
                raise CodInputError(f"entry {i}: {bad[0]!r} is not a path string", path=info_path)
            frame_id = str(entry.get("frame_id", Path(entry["pointcloud_path"]).stem))
            if frame_id in entries:
                raise CodInputError(
                    f"frame {frame_id!r} listed twice (entries {first[frame_id]} and {i})",
                    path=info_path,
                )
            entries[frame_id], first[frame_id] = entry, i
        return entries

    def _frames_found(self) -> list[str]:
        velodyne, hint = self.root / "velodyne", parent_hint(self.root)
        if not velodyne.is_dir():
            raise CodInputError(
                hint or "neither data_info.json nor a velodyne folder", path=self.root
            )
        parts = {"point cloud": (velodyne, ".pcd")}
        lists = os.path.lexists(self.root / "split_data.json") or os.path.lexists(
            self.root / "ImageSets"
        )
        if lists:  # see _read_index
            return frames_from_folders(parts, base=self.root)
        if self.split != "test":
            parts["label"] = (self.root / "label" / "virtuallidar", ".json")
        if not self.lidar_only:
            parts["image"] = (self.root / "image", ".jpg")
            parts["camera intrinsic"] = (self.root / "calib" / "camera_intrinsic", ".json")
            parts["extrinsic"] = (self.root / "calib" / "virtuallidar_to_camera", ".json")
        ids = frames_from_folders(parts, base=self.root)
        if not ids and hint:
            raise CodInputError(hint, path=self.root)
        return ids

    def _split_ids(self, ids: list[str]) -> list[str]:
        """The frames of the split list, in index order.

        A listed frame that the index lacks (no point cloud, or no entry of ``data_info.json``)
        is an error naming the list, as a listed KITTI frame without its files is: leaving it
        out would take its labels out of an evaluation without a word. The official DAIR-V2X
        tools skip such frames (a partial download); here the list must name the frames there.
        A listed id that is not an id of the index selects the one frame with the same number
        (``0`` or ``"0"`` is frame ``000000``, :func:`~cod_datasets.fileio.frame_key`).
        """
        split_json = self.root / "split_data.json"
        listing = self.root / "ImageSets" / f"{self.split}.txt"
        if self.split == "all":
            return ids
        if os.path.lexists(split_json):
            splits = read_split_lists(split_json)
            if self.split not in splits:
                raise CodInputError(
                    f"no split {self.split!r} (has: {', '.join(sorted(splits))})", path=split_json
                )
            wanted, source = sorted(splits[self.split]), split_json
        elif os.path.lexists(listing):
            wanted, source = read_id_list(listing), listing
        else:
            return ids
        known = set(ids)
        numbered: dict[str | int, str | None] = {}
        for i in ids:  # the ids with each number; None where two share one
            key = frame_key(i)
            numbered[key] = None if key in numbered else i
        chosen = {i if i in known else numbered.get(frame_key(i)) for i in wanted}
        absent = [i for i in wanted if i not in known and numbered.get(frame_key(i)) is None]
        if absent:
            info = os.path.lexists(self.root / "data_info.json")
            where = "data_info.json" if info else "velodyne/"
            shown = ", ".join(repr(i) for i in absent[:3]) + (", ..." if len(absent) > 3 else "")
            raise CodInputError(
                f"split {self.split!r} lists {len(absent)} of its {len(wanted)} frames that "
                f"{where} lacks ({shown}); list only the frames that are there",
                path=source,
            )
        return [i for i in ids if i in chosen]

    @property
    def frame_ids(self) -> list[str]:
        return self._ids

    def paths(self, frame_id: str) -> dict[str, Path]:
        """The files of one frame (from ``data_info.json`` when it names them)."""
        entry = self._entries.get(frame_id, {})
        defaults = {
            "pointcloud_path": f"velodyne/{frame_id}.pcd",
            "image_path": f"image/{frame_id}.jpg",
            "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{frame_id}.json",
            "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{frame_id}.json",
            "label_lidar_std_path": f"label/virtuallidar/{frame_id}.json",
        }
        get = {k: self.root / str(entry.get(k, v)) for k, v in defaults.items()}
        paths = {
            "velodyne": get["pointcloud_path"],
            "image": get["image_path"],
            "intrinsic": get["calib_camera_intrinsic_path"],
            "extrinsic": get["calib_virtuallidar_to_camera_path"],
            "label": get["label_lidar_std_path"],
        }
        if self.use_true_calibration:
            true = self.root / "calib" / "virtuallidar_to_camera_true" / f"{frame_id}.json"
            if true.is_file():
                paths["extrinsic"] = true
        return paths

    def load(self, frame_id: str) -> Frame:
        paths = self.paths(frame_id)
        points, pcd_info = read_pcd(paths["velodyne"], drop_invalid=self.drop_invalid_points)
        image, size = None, None
        if self.lidar_only:
            size = image_size_from_header(paths["image"]) if paths["image"].is_file() else None
        else:
            image = read_image_rgb(paths["image"])
            size = image.shape[:2]
        meta: dict[str, Any] = {
            "dataset": "dair-v2x-i",
            "split": self.split,
            "pcd": pcd_info,
            "paths": {k: str(v) for k, v in paths.items()},
        }
        calib = self._calibration(paths, size)
        annotations = None
        if os.path.lexists(paths["label"]) or self.split != "test":
            annotations, meta["source_types"], meta["boxes2d_known"] = self._annotations(
                paths["label"], calib, size
            )
        return Frame(
            frame_id=frame_id,
            points=points,
            image=image,
            calib=calib,
            annotations=annotations,
            meta=meta,
        )

    def _calibration(
        self, paths: dict[str, Path], size: tuple[int, int] | None
    ) -> Calibration | None:
        """The frame's calibration; None for a LiDAR-only frame without calibration files.

        Raises:
            CodInputError: a calibration file is missing while the other exists, or the frame
                is read with its image (a camera frame cannot do without a calibration).
        """
        if (
            self.lidar_only
            and not os.path.lexists(paths["intrinsic"])
            and not os.path.lexists(paths["extrinsic"])
        ):
            return None
        return Calibration.from_dair_json(
            intrinsic_path=paths["intrinsic"], extrinsic_path=paths["extrinsic"], image_size=size
        )

    def load_annotations(self, frame_id: str) -> Annotations | None:
        paths = self.paths(frame_id)
        if not os.path.lexists(paths["label"]) and self.split == "test":
            return None
        size = image_size_from_header(paths["image"]) if paths["image"].is_file() else None
        has_calib = os.path.lexists(paths["intrinsic"]) and os.path.lexists(paths["extrinsic"])
        calib = (
            Calibration.from_dair_json(
                intrinsic_path=paths["intrinsic"], extrinsic_path=paths["extrinsic"]
            )
            if has_calib
            else None
        )
        return self._annotations(paths["label"], calib, size)[0]

    def _annotations(
        self, path: Path, calib: Calibration | None, size: tuple[int, int] | None
    ) -> tuple[Annotations, list[str], list[bool]]:
        """Annotations, the source types and, per object, whether its 2D box is known."""
        objects = parse_dair_label(path)
        source = [o["type"] for o in objects]
        names = [CLASS_MERGE.get(t, t) if self.class_merge else t for t in source]
        boxes = np.array(
            [[*o["center"], *o["lwh"], o["yaw"]] for o in objects], np.float64
        ).reshape(-1, 7)
        boxes2d = np.array([o["box2d"] or [0, 0, 0, 0] for o in objects], np.float32).reshape(-1, 4)
        known2d = np.array([o["box2d"] is not None for o in objects], bool)
        alpha = np.array([o["alpha"] for o in objects], np.float32)
        if calib is not None and len(objects):
            location, _, ry = lidar_to_camera_boxes(boxes, calib)
            alpha = np.asarray(observation_angle(location, ry), np.float32)
            if not known2d.all() and size is not None:
                projected, _ = boxes3d_to_boxes2d(boxes[~known2d], calib, size)
                boxes2d[~known2d] = projected
                known2d[:] = True
        annotations = Annotations(
            boxes3d=boxes.astype(np.float32),
            boxes2d=boxes2d,
            labels=class_labels(names, self.class_names),
            names=names,
            truncation=np.array([min(o["truncated"], 1.0) for o in objects], np.float32),
            occlusion=np.array([int(o["occluded"]) for o in objects], np.int64),
            alpha=alpha,
            dontcare_boxes2d=np.zeros((0, 4), np.float32),
            class_names=self.class_names,
        )
        return annotations, source, known2d.tolist()


def build_dair(
    root: str | os.PathLike[str], split: str = "train", **options: Any
) -> DairV2XIDataset:
    """The ``dair-v2x-i`` dataset builder registered with the plugin system."""
    return DairV2XIDataset(root, split, **options)


__all__ = ["CLASS_MERGE", "DAIR_CLASSES", "DairV2XIDataset", "build_dair", "parse_dair_label"]
