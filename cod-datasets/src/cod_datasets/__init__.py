"""COD datasets: KITTI and DAIR-V2X-I adapters, a synthetic scene generator, consistent augmentation.

Heavy modules load on use; the plugin entry point is :mod:`cod_datasets.plugin`.
"""

__version__ = "0.1.0"
