"""COD core: data structures, geometry and calibration, the plugin system, RT-DETR, the `cod` command.

Sub-packages
------------
- :mod:`cod_core.structures` — ``Frame``, ``Annotations``, ``Detections3D``, ``ConsistentDetections``,
  ``Batch`` and :func:`~cod_core.structures.collate`.
- :mod:`cod_core.geometry` — ``Calibration``, KITTI label ⇄ LiDAR box conversion, box corners,
  projection into the image, calibration noise.
- :mod:`cod_core.plugins` — hook specs and the plugin manager (``get_detector``, ``list_detectors``...).
- :mod:`cod_core.detector` — the ``Detector3D`` protocol and its output types.
- :mod:`cod_core.rtdetr` — the RT-DETR image branch.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cod-core")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
