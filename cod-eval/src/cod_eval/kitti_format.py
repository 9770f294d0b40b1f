"""KITTI object files: the line layout, and where its reader, writer and objects live.

A KITTI line holds, in order (all in the rectified camera frame of the left colour camera):

====  ==============  ====================================================================
col   field           meaning
====  ==============  ====================================================================
1     type            class name (``Car``, ``Pedestrian``, ..., ``DontCare``)
2     truncated       0..1 (labels; result files carry -1)
3     occluded        0, 1, 2, 3 (labels; result files carry -1)
4     alpha           observation angle, radians; -10 means "not given"
5-8   bbox            x1, y1, x2, y2 in pixels of the original image
9-11  dimensions      height, width, length in metres; -1 means "not given"
12-14 location        x, y, z of the bottom centre, metres (y points down); -1000 "not given"
15    rotation_y      yaw about the camera y axis, radians; -10 "not given"
16    score           result files only: detection confidence
====  ==============  ====================================================================

Label files have exactly 15 columns and result files exactly 16 on every non-blank line. An
empty file is a frame without objects; a leading UTF-8 byte-order mark is dropped. A
malformed line raises :class:`KittiFormatError` naming file and line.

One parser, one writer, by role (this module re-exports them, so older imports work):

- :mod:`cod_eval.kitti_columns`: column layout, :class:`KittiFormatError`, the value rules
  (finite as float32; sizes >= 0 or ``-1 -1 -1``);
- :mod:`cod_eval.kitti_objects`: :class:`KittiObjects`, one frame in memory;
- :mod:`cod_eval.kitti_reader`: :func:`read_text`, :func:`parse_kitti_text`,
  :func:`parse_kitti_files`, :func:`read_kitti_file`;
- :mod:`cod_eval.kitti_writer`: :func:`format_kitti_lines`, :func:`write_kitti_file`.
"""

from __future__ import annotations

from cod_eval.kitti_columns import COLUMN_NAMES, NUM_COLUMNS, FileKind, KittiFormatError
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_reader import parse_kitti_files, parse_kitti_text, read_kitti_file, read_text
from cod_eval.kitti_writer import format_kitti_lines, write_kitti_file

__all__ = [
    "COLUMN_NAMES",
    "NUM_COLUMNS",
    "FileKind",
    "KittiFormatError",
    "KittiObjects",
    "format_kitti_lines",
    "parse_kitti_files",
    "parse_kitti_text",
    "read_kitti_file",
    "read_text",
    "write_kitti_file",
]
