"""Measure: per-frame threshold, sub-pixel edges, the rim and inner-disk ellipses, calibration."""
