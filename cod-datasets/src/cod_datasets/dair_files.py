"""DAIR-V2X-I files: the class names, JSON reading, label files and ``split_data.json``.

Every reader raises :class:`cod_core.errors.CodInputError` (one line naming the file) for bad
input: invalid JSON, a key given twice in one object, a value that is not a finite number or
does not fit float32, a split that is not a list of frame ids or names a frame twice.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Sequence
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
    """``value`` as a float that is finite and fits float32 (boxes are stored as float32);
    a JSON boolean is no number (Python would read ``true`` as 1)."""
    try:
        if isinstance(value, bool) or (isinstance(value, str) and "_" in value):
            raise TypeError  # float() reads "1_5" as 15
        out = float(value)
    except (TypeError, ValueError):
        raise CodInputError(
            f"object {index}: {key} is {_json_kind(value)}, not a number", path=path
        ) from None
    except OverflowError:  # an integer beyond float64
        raise CodInputError(f"object {index}: {key} is too large for float32", path=path) from None
    if not np.isfinite(out):
        raise CodInputError(f"object {index}: {key} is NaN or infinite", path=path)
    if abs(out) > _FLOAT32_MAX:
        raise CodInputError(
            f"object {index}: {key} ({out:.3g}) is too large for float32", path=path
        )
    return out


def read_split_lists(path: Path) -> dict[str, list[str]]:
    """``split_data.json``: an object mapping each split name to a list of frame ids.

    An id is a string or a whole number; a number comes back as its digits (``3`` → ``"3"``),
    which select the frame with that number (``000003``) as a string without the zero padding
    does (:meth:`cod_datasets.dair.DairV2XIDataset._split_ids`). A frame listed twice in one
    split (the same id, or the same number: ``3``, ``"000003"``) is an error naming both
    entries, as in a split list.
    """
    splits = read_dair_json(path, "split")
    if not isinstance(splits, dict):
        raise CodInputError(
            f"expected a JSON object of split name -> list of frame ids, got {type(splits).__name__}",
            path=path,
        )
    out = {}
    for name, ids in splits.items():
        if not isinstance(ids, list):
            raise CodInputError(
                f"split {name!r} is not a list of frame ids (got {type(ids).__name__})", path=path
            )
        bad = next((k for k, i in enumerate(ids)
                    if not isinstance(i, (str, int)) or isinstance(i, bool)), None)  # fmt: skip
        if bad is not None:
            raise CodInputError(
                f"split {name!r}: entry {bad} is {_json_kind(ids[bad])}, not a frame id (a "
                "string, or a whole number)",
                path=path,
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
        out[name] = [str(i) for i in ids]
    return out


def _json_kind(value: Any) -> str:
    """What a JSON value is, in JSON's words (``null``, ``a list``, ...), for error messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"a boolean ({json.dumps(value)})"
    if isinstance(value, (int, float, str)):
        shown = repr(value) if len(repr(value)) <= 24 else repr(value)[:21] + "..."
        return f"{'a string' if isinstance(value, str) else 'a number'} ({shown})"
    return "a list" if isinstance(value, list) else "an object"


def _section(
    obj: dict[str, Any], key: str, *, fields: Sequence[str], path: Path, index: int
) -> list[float]:
    """The numbers ``fields`` of the JSON object ``obj[key]`` (``3d_location``: x, y, z)."""
    value = obj[key]
    if not isinstance(value, dict):
        raise CodInputError(
            f"object {index}: {key} is {_json_kind(value)}, expected an object with keys "
            f"{', '.join(fields)}",
            path=path,
        )
    absent = [k for k in fields if k not in value]
    if absent:
        raise CodInputError(f"object {index}: {key} lacks key {absent[0]!r}", path=path)
    return [_number(value[k], key=f"{key}.{k}", path=path, index=index) for k in fields]


def _state(obj: dict[str, Any], key: str, *, path: Path, index: int) -> int:
    """``truncated_state`` / ``occluded_state``: 0, 1 or 2 (DAIR-V2X's label spec), absent 0.

    The spec gives integers; the dataset writes them as strings (``"1"``). A value outside
    0-2 or a fraction would be a wrong KITTI difficulty level, so it is an error."""
    value = obj.get(key, 0)
    number = None
    if isinstance(value, (int, float, str)) and not isinstance(value, bool):
        with contextlib.suppress(ValueError, OverflowError):
            number = float(value) if "_" not in str(value) else None  # float("0_1") is 1
    if number not in (0.0, 1.0, 2.0):
        raise CodInputError(
            f"object {index}: {key} is {_json_kind(value)}, expected 0, 1 or 2", path=path
        )
    return int(number)


def _dair_object(obj: Any, *, path: Path, index: int) -> dict[str, Any]:
    """One label object as plain values; a missing key or a value of the wrong JSON type is
    an error naming the object, the key, what was expected and what was found."""
    if not isinstance(obj, dict):
        raise CodInputError(f"object {index} is {_json_kind(obj)}, expected an object", path=path)
    absent = [k for k in ("type", "3d_location", "3d_dimensions", "rotation") if k not in obj]
    if absent:
        raise CodInputError(f"object {index} lacks key {absent[0]!r}", path=path)
    raw_type = obj["type"]
    if not isinstance(raw_type, str):
        raise CodInputError(
            f"object {index}: type is {_json_kind(raw_type)}, expected a string", path=path
        )
    where: dict[str, Any] = {"path": path, "index": index}
    lwh = _section(obj, "3d_dimensions", fields="lwh", **where)
    if min(lwh) < 0:
        raise CodInputError(
            f"object {index}: negative box size (l={lwh[0]}, w={lwh[1]}, h={lwh[2]}); "
            "3d_dimensions must be >= 0",
            path=path,
        )
    box2d = obj.get("2d_box")
    return {
        "type": _CANONICAL.get(raw_type.lower(), raw_type),
        "center": _section(obj, "3d_location", fields="xyz", **where),
        "lwh": lwh,
        "yaw": _number(obj["rotation"], key="rotation", **where),
        "truncated": float(_state(obj, "truncated_state", **where)),
        "occluded": float(_state(obj, "occluded_state", **where)),
        "alpha": _number(obj.get("alpha", 0), key="alpha", **where),
        "box2d": None
        if box2d is None
        else _section(obj, "2d_box", fields=("xmin", "ymin", "xmax", "ymax"), **where),
    }


def parse_dair_label(path: Path) -> list[dict[str, Any]]:
    """The objects of a ``label/virtuallidar`` (or ``label/camera``) JSON file, values as floats.

    Raises:
        CodInputError: one line naming the file and the object: a missing key, a value of the
            wrong JSON type, a number that is not finite or too large for float32, a negative
            box size, a truncated/occluded state other than 0, 1 or 2, an inverted 2D box.
    """
    data = read_dair_json(path, "label")
    if not isinstance(data, list):
        raise CodInputError("expected a JSON list of objects", path=path)
    out = []
    for i, obj in enumerate(data):
        item = _dair_object(obj, path=path, index=i)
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
