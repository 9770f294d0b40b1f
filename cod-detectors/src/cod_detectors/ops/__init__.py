"""Operators of the COD detectors: voxelization, sparse convolution, box ops."""
