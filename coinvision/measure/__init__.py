"""Measure: per-frame threshold, sub-pixel edges, the rim and inner-disk ellipses, calibration.

Public API (imported lazily, so ``import coinvision.measure`` stays light):

- :class:`MeasureConfig` — the stage's tuning parameters;
- :func:`measure_frame` (one image → :class:`FrameMeasurement`) and :func:`measure_frames`
  (a sequence of frames → list);
- :func:`measurements_table` — the per-frame DataFrame (frames.csv's measurement columns);
- :func:`frame_calibration`, :func:`check_calibration` → :class:`CalibrationReport` — the
  two-circle calibration check.
"""

from __future__ import annotations

import importlib
from typing import Any

from coinvision.measure.config import MeasureConfig
from coinvision.measure.types import FLAGS, REJECTING_FLAGS, FrameMeasurement

_LAZY = {
    "measure_frame": "coinvision.measure.frame",
    "measure_frames": "coinvision.measure.frame",
    "measurements_table": "coinvision.measure.table",
    "COLUMNS": "coinvision.measure.table",
    "frame_calibration": "coinvision.measure.calibration",
    "check_calibration": "coinvision.measure.calibration",
    "CalibrationConfig": "coinvision.measure.calibration",
    "CalibrationReport": "coinvision.measure.calibration",
    "FrameCalibration": "coinvision.measure.calibration",
}

__all__ = ["FLAGS", "REJECTING_FLAGS", "FrameMeasurement", "MeasureConfig", *_LAZY]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
