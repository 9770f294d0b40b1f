"""DAIR-V2X-I files: the class names, JSON reading, label files and ``split_data.json``.

Every reader raises :class:`cod_core.errors.CodInputError` (one line naming the file) for bad
input: invalid JSON, a key given twice in one object, a value that is not a finite number or
does not fit float32, a split that is not a list of frame ids or names a frame twice.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cod_core.errors import CodInputError
from cod_datasets.fileio import frame_key, read_file_text

DAIR_CLASSES = (
    "Car",
    "Truck",
    "Van",
    "Bus",
    "Pedestrian",
    "Cyclist",
    "Tricyclist",
    "Motorcyclist",
    "Barrowlist",
    "Trafficcone",
)
CLASS_MERGE = {
    "Truck": "Car",
    "Van": "Car",
    "Bus": "Car",
    "Motorcyclist": "Cyclist",
    "Tricyclist": "Cyclist",
}
_CANONICAL = {name.lower(): name for name in DAIR_CLASSES}


def read_dair_json(path: Path, what: str) -> Any:
    """A JSON file; a key given twice in one object is an error (``json`` keeps the last)."""
    text = read_file_text(path, what)

    def unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise CodInputError(f"key {key!r} given twice in one object", path=path)
            out[key] = value
        return out

    try:
        return json.loads(text, object_pairs_hook=unique)
    except json.JSONDecodeError as exc:
        raise CodInputError(f"not valid JSON ({exc})", path=path) from None


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _number(value: Any, *, key: str, path: Path, index: int) -> float:
    """``value`` as a float that is finite and fits float32 (boxes are stored as float32)."""
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError):
        raise CodInputError(
            f"object {index}: {key} is not a number ({value!r})", path=path
        ) from None
    if not np.isfinite(out):
        raise CodInputError(f"object {index}: {key} is NaN or infinite", path=path)
    if abs(out) > _FLOAT32_MAX:
        raise CodInputError(
            f"object {index}: {key} ({out:.3g}) is too large for float32", path=path
        )
    return out


def read_split_lists(path: Path) -> dict[str, set[str]]:
    """``split_data.json``: an object mapping each split name to a list of frame ids.

    A frame listed twice in one split (the same id, or the same number: ``3``, ``"000003"``)
    is an error naming both entries, as in a split list.
    """
    splits = read_dair_json(path, "split")
    if not isinstance(splits, dict):
        raise CodInputError(
            f"expected a JSON object of split name -> list of frame ids, got {type(splits).__name__}",
            path=path,
        )
    out = {}
    for name, ids in splits.items():
        if not isinstance(ids, list) or not all(isinstance(i, (str, int)) for i in ids):
            raise CodInputError(
                f"split {name!r} is not a list of frame ids (got {type(ids).__name__})", path=path
            )
        first: dict[str | int, int] = {}
        for index, frame_id in enumerate(ids):
            key = frame_key(frame_id)
            if key in first:
                before = first[key]
                same = ids[before] == frame_id
                where = (
                    f"entries {before} and {index}"
                    if same
                    else f"entry {before} as {ids[before]!r}, entry {index} as {frame_id!r}"
                )
                shown = repr(frame_id) if same else str(key)
                raise CodInputError(
                    f"split {name!r} lists frame {shown} twice ({where})", path=path
                )
            first[key] = index
        out[name] = {str(i) for i in ids}
    return out


def parse_dair_label(path: Path) -> list[dict[str, Any]]:
    """The objects of a ``label/virtuallidar`` (or ``label/camera``) JSON file, values as floats."""
    data = read_dair_json(path, "label")
    if not isinstance(data, list):
        raise CodInputError("expected a JSON list of objects", path=path)
    out = []
    for i, obj in enumerate(data):
        try:
            loc, dims, box2d = obj["3d_location"], obj["3d_dimensions"], obj.get("2d_box")
            raw_type = str(obj["type"])
            item = {
                "type": _CANONICAL.get(raw_type.lower(), raw_type),
                "center": [
                    _number(loc[k], key=f"3d_location.{k}", path=path, index=i) for k in "xyz"
                ],
                "lwh": [
                    _number(dims[k], key=f"3d_dimensions.{k}", path=path, index=i) for k in "lwh"
                ],
                "yaw": _number(obj["rotation"], key="rotation", path=path, index=i),
                "truncated": _number(
                    obj.get("truncated_state", 0), key="truncated_state", path=path, index=i
                ),
                "occluded": _number(
                    obj.get("occluded_state", 0), key="occluded_state", path=path, index=i
                ),
                "alpha": _number(obj.get("alpha", 0), key="alpha", path=path, index=i),
                "box2d": None
                if box2d is None
                else [
                    _number(box2d[k], key=f"2d_box.{k}", path=path, index=i)
                    for k in ("xmin", "ymin", "xmax", "ymax")
                ],
            }
        except (KeyError, TypeError) as exc:
            raise CodInputError(f"object {i} lacks key {exc}", path=path) from None
        box = item["box2d"]
        if box is not None and (box[0] > box[2] or box[1] > box[3]):  # as cod-eval's readers
            raise CodInputError(
                f"object {i}: inverted 2d_box (xmin={box[0]}, ymin={box[1]}, xmax={box[2]},"
                f" ymax={box[3]}); a box needs xmin <= xmax and ymin <= ymax",
                path=path,
            )
        out.append(item)
    return out


__all__ = ["CLASS_MERGE", "DAIR_CLASSES", "parse_dair_label", "read_dair_json", "read_split_lists"]
