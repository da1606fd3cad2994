"""The painted inner disk: the white component inside the coin, its sub-pixel edge, its
ellipse and the tests that it lies in the face's plane.

Ellipses follow docs/conventions.md §1 (ROI coordinates here).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.measure.config import MeasureConfig
from coinvision.measure.rim import _first_ellipse, _refine, _residual_check_ellipse


def _inner_method(cfg: MeasureConfig) -> str:
    """The inner disk's algebraic fit: AMS (nearest maximum likelihood, docs/conventions.md §6)
    where it is
    refined afterwards, else the direct fit."""
    return "ams" if cfg.fit_method == "refined" else "direct"

def _measure_inner(roi: np.ndarray, white_mask: np.ndarray, dark: float, white: float,
                   rim: Ellipse, cfg: MeasureConfig, *, plane: Ellipse | None = None
                   ) -> tuple[Ellipse | None, np.ndarray | None, str, float]:
    """The painted disk's ellipse and edge points (ROI coordinates), the reason if none, and
    the white level. The ellipse is OpenCV's algebraic fit (:func:`_inner_method`), with the
    residual test.

    The disk lies in the face's plane: its b/a must agree with ``plane``'s (the mid-plane
    ellipse, else the silhouette's) within ``inner_ratio_tolerance``, and so must its major
    axis's angle within ``inner_angle_tolerance`` where the ellipses are not near face-on.
    """
    contours, _ = cv2.findContours(white_mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None, None, "no white component inside the coin", white
    c = max(contours, key=cv2.contourArea)
    area = cv2.contourArea(c)
    if area < cfg.min_inner_area_fraction * rim.area or len(c) < 6:
        return None, None, f"white component too small ({area:.0f} px²)", white
    pts = c[:, 0, :].astype(np.float64)
    if cfg.subpixel:
        pts = _refine(roi, pts, white, dark, cfg)
        if pts is None:
            return None, None, "inner edge not found along most of the outline", white
    e = _first_ellipse(pts, _inner_method(cfg))
    if e is None:
        return None, None, "inner fit failed: no ellipse through the edge points", white
    why = _residual_check_ellipse(e, pts, cfg, "inner")
    if why:
        return None, None, why, white
    r = rim
    if math.hypot(e.cx - r.cx, e.cy - r.cy) > r.b + 2.0 or e.a >= r.a:
        return None, None, "inner ellipse not inside the rim", white
    if plane is not None:
        if abs(e.axis_ratio - plane.axis_ratio) > cfg.inner_ratio_tolerance:
            return None, None, (f"inner b/a {e.axis_ratio:.3f} disagrees with the rim's "
                          f"{plane.axis_ratio:.3f}"), white
        d_th = abs(math.remainder(e.theta - plane.theta, math.pi))
        if plane.axis_ratio < 0.9 and d_th > cfg.inner_angle_tolerance:
            return None, None, (f"inner angle {e.theta:.3f} disagrees with the rim's "
                          f"{plane.theta:.3f}"), white
    return e, pts, "", white
