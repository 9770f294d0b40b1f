"""COD detectors: PointPillars, SECOND, PillarNet and CenterPoint on a pure-torch sparse convolution."""
