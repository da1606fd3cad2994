"""The measure stage's access to the geometry core's ellipse fits (docs/conventions.md §1
normalisation)."""

from __future__ import annotations

import math

import numpy as np

from coinvision.geometry.ellipse import (
    Ellipse,
    EllipseFit,
    FitFailure,
    fit_ellipse,
    fit_ellipse_cv2,
)


def cv2_box_to_ellipse(box: tuple) -> Ellipse | None:
    """An OpenCV RotatedRect ((cx, cy), (w, h), angle°) as an Ellipse (docs/conventions.md §1,
    through
    :meth:`Ellipse.from_cv2_box`), or None if OpenCV returned no proper ellipse."""
    (cx, cy), (w, h), ang = box
    if not (w > 0 and h > 0 and math.isfinite(cx + cy + w + h + ang)):
        return None
    return Ellipse.from_cv2_box(box)


def fit(points: np.ndarray, method: str) -> EllipseFit | FitFailure:
    """Fit an ellipse to (n, 2) points (u, v), px, with the geometry core: ``"refined"``
    by ``fit_ellipse``; ``"direct"`` and ``"ams"`` by ``fit_ellipse_cv2`` (OpenCV's C; the
    direct fit is the same Fitzgibbon estimator as ``fit_ellipse_direct``; both with the same
    first-order rms and covariance)."""
    if method in ("direct", "ams"):
        return fit_ellipse_cv2(points, method=method)  # type: ignore[arg-type]
    return fit_ellipse(points, method=method)  # type: ignore[arg-type]

