"""The training and prediction engine (filled in below)."""
