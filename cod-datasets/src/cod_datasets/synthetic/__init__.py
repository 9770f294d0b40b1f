"""Synthetic scenes written as real KITTI or DAIR-V2X-I files (the default data of ``cod run``).

Use :func:`write_synthetic_dataset` (or ``cod data synth``); the adapters then read the files.
:func:`synthetic_cache_key` names a set by every option that changes its files (a cache of
generated sets is keyed by it; ``synthetic_meta.json`` records it as ``cache_key``).
"""

from cod_datasets.synthetic.settings import (
    DEFAULT_DAIR_IMAGE_SCALE,
    FORMATS,
    GENERATOR_VERSION,
    generator_settings,
    synthetic_cache_key,
)
from cod_datasets.synthetic.writer import write_synthetic_dataset

__all__ = [
    "DEFAULT_DAIR_IMAGE_SCALE",
    "FORMATS",
    "GENERATOR_VERSION",
    "generator_settings",
    "synthetic_cache_key",
    "write_synthetic_dataset",
]
