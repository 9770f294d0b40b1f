"""The detectors and their parts (voxel feature encoders, backbones, heads)."""
