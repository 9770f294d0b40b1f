"""Synthetic scenes written as real KITTI or DAIR-V2X-I files (the default data of ``cod run``).

Use :func:`write_synthetic_dataset` (or ``cod data synth``); the adapters then read the files.
"""

from cod_datasets.synthetic.writer import FORMATS, GENERATOR_VERSION, write_synthetic_dataset

__all__ = ["FORMATS", "GENERATOR_VERSION", "write_synthetic_dataset"]
