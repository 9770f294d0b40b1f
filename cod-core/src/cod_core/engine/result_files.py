"""Result files of DESIGN.md's layout: ``data/``, ``image_only/`` and ``label_2/`` per frame.

:func:`write_result_frame` is the one code path from detections to result files: 3D columns
through the frame's TRUE calibration, bbox columns from the detections' 2D boxes, written by
cod-eval's writer, atomically (:func:`cod_eval.write_kitti_file`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from cod_core.errors import CodInputError
from cod_core.kitti_objects import detections_to_kitti, frame_to_kitti, image_only_to_kitti
from cod_core.structures import ConsistentDetections, Detections3D, Frame
from cod_eval import write_kitti_file

__all__ = [
    "IMAGE_ONLY_DIR",
    "LABEL_DIR",
    "RESULT_DIR",
    "check_results_folder",
    "holds_prediction",
    "write_label_frame",
    "write_result_frame",
]

RESULT_DIR = "data"
IMAGE_ONLY_DIR = "image_only"
LABEL_DIR = "label_2"
#: the folders a prediction replaces whole when it publishes
RESULT_FOLDERS = (RESULT_DIR, IMAGE_ONLY_DIR, LABEL_DIR)


def holds_prediction(out_dir: Path) -> bool:
    """Whether ``out_dir/meta.json`` is the meta file of a prediction."""
    try:
        meta = json.loads((out_dir / "meta.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and "method" in meta and "frames" in meta


def check_results_folder(out_dir: Path) -> None:
    """Refuse ``out_dir`` as a prediction's output when it is not a folder, or when it holds a
    ``data/``, ``image_only/`` or ``label_2/`` that no prediction wrote: publishing replaces
    those folders whole, and a dataset root's ``label_2/`` or a user's own ``data/`` folder
    must not be lost."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CodInputError("is not a folder (the output of a prediction is one)", path=out_dir)
    present = [f"{name}/" for name in RESULT_FOLDERS if (out_dir / name).exists()]
    present += ["meta.json"] if (out_dir / "meta.json").exists() else []
    if present and not holds_prediction(out_dir):
        raise CodInputError(
            f"holds {', '.join(present)} but no meta.json of a prediction; a prediction replaces"
            " those whole, so it does not write here: use another --out",
            path=out_dir,
        )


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
