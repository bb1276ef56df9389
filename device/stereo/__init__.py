"""Stereo: the virtual focal, how the modules sit (rotation, per-unit calibration) and disparity by matching."""
