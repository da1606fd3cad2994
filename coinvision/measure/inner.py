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
from coinvision.measure.rim import (
    _first_ellipse,
    _refine,
    _residual_check_ellipse,
    largest_outline,
    moved_by_model,
)
from coinvision.measure.subpixel import ellipse_coverage, model_image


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
    if cfg.subpixel:        # the edge measurement's own bias (the edge model), taken out
        base = pts
        for _ in range(cfg.edge_model_passes):
            moved = _edge_model_correction(base, e, roi.shape, white, dark, cfg)
            e1 = _first_ellipse(moved, _inner_method(cfg)) if moved is not None else None
            if e1 is None:
                break
            pts, e = moved, e1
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


def _edge_model_correction(pts: np.ndarray, e: Ellipse, shape: tuple[int, int],
                           white: float, dark: float, cfg: MeasureConfig
                           ) -> np.ndarray | None:
    """The painted disk's edge points with the edge measurement's own bias taken out.

    The measurement (segmentation, pixel outline, half-level crossings) is run on the image
    an ideal sensor takes of the ellipse ``e`` itself (:func:`ellipse_coverage`, white on
    black), and each of its points' signed distance from ``e`` is its error: on a thin
    ellipse the half-level contour is pulled in at the highly curved ends of the major axis
    (by about s²κ/2 for an edge blur s, κ up to a/b²) and the outline's pixels bias the
    crossings on its sides. Each of ``pts`` is moved back along ``e``'s normal by the error
    of the nearest model point (none farther than 1 px: no move). None where the model's
    edge is not found.
    """
    sim = model_image(ellipse_coverage(e, shape), white, dark)
    t_in = dark + cfg.inner_level * (white - dark)
    pix = largest_outline((sim > t_in).view(np.uint8))      # 1: the disk
    model = _refine(sim, pix, white, dark, cfg) if pix is not None else None
    if model is None or len(model) < 6:
        return None
    return moved_by_model(pts, model, e.signed_distance(model), e)
