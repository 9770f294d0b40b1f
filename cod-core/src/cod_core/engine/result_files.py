"""Result files of DESIGN.md's layout: ``data/``, ``image_only/`` and ``label_2/`` per frame.

:func:`write_result_frame` is the one code path from detections to result files: 3D columns
through the frame's TRUE calibration, bbox columns from the detections' 2D boxes, written by
cod-eval's writer, atomically (:func:`cod_eval.write_kitti_file`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from cod_core.kitti_objects import detections_to_kitti, frame_to_kitti, image_only_to_kitti
from cod_core.structures import ConsistentDetections, Detections3D, Frame
from cod_eval import write_kitti_file

__all__ = ["IMAGE_ONLY_DIR", "LABEL_DIR", "RESULT_DIR", "write_label_frame", "write_result_frame"]

RESULT_DIR = "data"
IMAGE_ONLY_DIR = "image_only"
LABEL_DIR = "label_2"


def write_result_frame(
    out_dir: str | Path,
    frame: Frame,
    detections: ConsistentDetections | Detections3D,
    class_names: Sequence[str],
) -> Path:
    """Write ``out_dir/data/<frame_id>.txt`` (16 columns, line ``i`` = object ``i``) and, for
    consistent detections, ``out_dir/image_only/<frame_id>.txt``. Returns the result file."""
    out_dir = Path(out_dir)
    path = write_kitti_file(
        out_dir / RESULT_DIR / f"{frame.frame_id}.txt",
        detections_to_kitti(detections, frame, class_names),
    )
    if isinstance(detections, ConsistentDetections):
        write_kitti_file(
            out_dir / IMAGE_ONLY_DIR / f"{frame.frame_id}.txt",
            image_only_to_kitti(detections.image_only, frame.frame_id, class_names),
        )
    return path


def write_label_frame(out_dir: str | Path, frame: Frame) -> Path:
    """Write the frame's ground truth as ``out_dir/label_2/<frame_id>.txt`` (15 columns)."""
    return write_kitti_file(
        Path(out_dir) / LABEL_DIR / f"{frame.frame_id}.txt", frame_to_kitti(frame)
    )
