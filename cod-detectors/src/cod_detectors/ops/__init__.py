"""Operators of the COD detectors: voxelization, sparse convolution, anchors, coders, losses.

Box overlaps and rotated NMS live in :mod:`cod_core.geometry` (the fusion uses them too);
``cod_detectors.ops.iou3d`` and ``cod_detectors.ops.nms`` re-export them.
"""
