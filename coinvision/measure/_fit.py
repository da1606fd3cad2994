"""Private shim: the ellipse fit used by the measure stage.

Uses :func:`coinvision.geometry.ellipse.fit_ellipse` when the geometry core provides it; until
then a stand-in built on OpenCV's direct fit, normalised to GUIDE §1.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from coinvision.geometry import ellipse as _geom
from coinvision.geometry.ellipse import Ellipse, EllipseFit, FitFailure
from coinvision.measure.subpixel import ellipse_residuals

_GEOM_FIT = getattr(_geom, "fit_ellipse", None)


def cv2_box_to_ellipse(box: tuple) -> Ellipse | None:
    """An OpenCV RotatedRect ((cx, cy), (w, h), angle°) as an Ellipse (GUIDE §1), or None."""
    (cx, cy), (w, h), ang = box
    if not (np.isfinite([cx, cy, w, h, ang]).all() and w > 0 and h > 0):
        return None
    theta = math.radians(ang)
    a, b = 0.5 * w, 0.5 * h
    if b > a:
        a, b = b, a
        theta += 0.5 * math.pi
    theta %= math.pi
    return Ellipse(float(cx), float(cy), float(a), float(b), float(theta))


def _numeric_cov(e: Ellipse, pts: np.ndarray, sigma: float) -> np.ndarray:
    p0 = np.array([e.cx, e.cy, e.a, e.b, e.theta])
    r0 = ellipse_residuals(e, pts)
    jac = np.empty((len(pts), 5))
    for k in range(5):
        h = 1e-5 * max(1.0, abs(p0[k]))
        p = p0.copy()
        p[k] += h
        jac[:, k] = (ellipse_residuals(Ellipse(*p), pts) - r0) / h
    try:
        return sigma * sigma * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return np.full((5, 5), np.nan)


def fit(points: np.ndarray, method: str) -> EllipseFit | FitFailure:
    """Fit an ellipse to (n, 2) points (u, v), px; see the geometry core's ``fit_ellipse``."""
    if _GEOM_FIT is not None:
        return _GEOM_FIT(points, method=method)
    if len(points) < 6:
        return FitFailure("too few points")
    box = cv2.fitEllipseDirect(points.astype(np.float32))
    e = cv2_box_to_ellipse(box)
    if e is None:
        return FitFailure("degenerate")
    r = ellipse_residuals(e, points)
    rms = float(np.sqrt(np.mean(r * r)))
    cov = _numeric_cov(e, points, max(rms, 1e-6))
    return EllipseFit(e, rms, cov, len(points), "direct")


def se_axis_ratio(f: EllipseFit) -> float:
    """Standard error of b/a from the fit's covariance (delta method)."""
    v = getattr(f, "se_axis_ratio", None)
    if v is not None:
        return float(v)
    a, b = f.ellipse.a, f.ellipse.b
    g = np.array([0.0, 0.0, -b / (a * a), 1.0 / a, 0.0])
    return float(np.sqrt(max(g @ f.cov @ g, 0.0)))


def se_theta(f: EllipseFit) -> float:
    """Standard error of θ, rad."""
    v = getattr(f, "se_theta", None)
    if v is not None:
        return float(v)
    return float(np.sqrt(max(f.cov[4, 4], 0.0)))
