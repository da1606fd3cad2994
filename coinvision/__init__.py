"""coinvision: the precession angle psi of tossed coins from high-speed footage.

Pipeline stages, one sub-package each, in the order the data travels::

    ingest -> measure -> normals -> estimate -> report

``geometry`` and ``physics`` hold the pure numerics that the stages share; ``synth`` makes
rendered test footage with known truth; ``batch`` runs many tosses; ``commands`` and ``cli``
are the command line. Conventions (image, camera frame, ellipse angle, normal, time):
``docs/conventions.md``; where each kind of change goes: ``docs/architecture.md``.

The public API, imported on first use (``import coinvision`` itself loads no numpy):

- :func:`analyse` (frames, a reader or a path → :class:`Analysis` with ``.summary``,
  ``.frames``, ``.psi``, ``.p``, ``.write``) and :func:`measure_table` (frames → the
  per-frame measurement table, no ψ);
- the building blocks: :func:`open_toss` (a path → a lazily read toss),
  :func:`measure_frames` (frames → one measurement per frame), :func:`fit_ellipse`
  (points → an ellipse fit), :func:`p_same_side` (p(ψ), Theorem 2) and
  :func:`p_same_side_general` (p(ψ, φ), Theorem 2*), :func:`load_pipeline`;
- the errors :class:`InputError` and :class:`AnalysisError`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported on first access).
_LAZY: dict[str, str] = {
    "analyse": "coinvision.api",
    "measure_table": "coinvision.api",
    "Analysis": "coinvision.api",
    "ArrayFrames": "coinvision.api",
    "open_toss": "coinvision.ingest.toss",
    "measure_frames": "coinvision.measure.frame",
    "fit_ellipse": "coinvision.geometry.ellipse",
    "Ellipse": "coinvision.geometry.ellipse",
    "p_same_side": "coinvision.physics.probability",
    "p_same_side_general": "coinvision.physics.probability",
    "load_pipeline": "coinvision.pipeline_config",
    "InputError": "coinvision.errors",
    "AnalysisError": "coinvision.errors",
}

__all__ = [
    "Analysis",
    "AnalysisError",
    "ArrayFrames",
    "Ellipse",
    "InputError",
    "__version__",
    "analyse",
    "fit_ellipse",
    "load_pipeline",
    "measure_frames",
    "measure_table",
    "open_toss",
    "p_same_side",
    "p_same_side_general",
]

if TYPE_CHECKING:
    from coinvision.api import Analysis, ArrayFrames, analyse, measure_table
    from coinvision.errors import AnalysisError, InputError
    from coinvision.geometry.ellipse import Ellipse, fit_ellipse
    from coinvision.ingest.toss import open_toss
    from coinvision.measure.frame import measure_frames
    from coinvision.physics.probability import p_same_side, p_same_side_general
    from coinvision.pipeline_config import load_pipeline


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'coinvision' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
