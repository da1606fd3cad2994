"""The painted marker: the mid-grey blob of the face's black annulus with the marker's size
and round shape where the marker can be, and its grey-weighted centroid.

Ellipses follow docs/conventions.md §1 (ROI coordinates here).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.jit import kernel
from coinvision.measure.coin import _disk
from coinvision.measure.config import MeasureConfig


def _marker_like(moments: np.ndarray, face: Ellipse, centres: list[np.ndarray],
                 cfg: MeasureConfig) -> float:
    """How far a blob is from the painted marker's shape, or inf if it is not one.

    ``moments``: the blob's pixels' mean (u, v) and (population) covariance (uu, vv, uv),
    px and px² (:func:`_blob_moments`).

    In the face's normalised coordinates (x/a along the major axis, y/b along the minor,
    about a candidate face centre), the marker is a disk of radius ``marker_radius_ratio``
    centred at ``marker_offset_ratio`` from the centre: its pixels have a mean radius near
    the offset and a spread (standard deviation per axis) of about half the radius, the same
    along and across the radius. A piece of the rim band of a thick coin (a thin crescent
    along the silhouette) is too thin across and too elongated. Returns the
    smallest |radius − offset| over the candidate centres among those that pass.

    Each centre's normalised mean and the spreads along any direction follow from the
    moments linearly.
    """
    mu_u, mu_v = float(moments[0]), float(moments[1])
    cuu, cvv, cuv = float(moments[2]), float(moments[3]), float(moments[4])
    c, s = math.cos(face.theta), math.sin(face.theta)
    ia, ib = 1.0 / face.a, 1.0 / face.b
    # covariance of the normalised coordinates x = (c·u + s·v)/a, y = (−s·u + c·v)/b
    sxx = (c * c * cuu + 2 * c * s * cuv + s * s * cvv) * ia * ia
    syy = (s * s * cuu - 2 * c * s * cuv + c * c * cvv) * ib * ib
    sxy = (-c * s * cuu + (c * c - s * s) * cuv + c * s * cvv) * ia * ib
    r_m = cfg.marker_radius_ratio
    best = math.inf
    for cen in centres:
        eu, ev = mu_u - float(cen[0]), mu_v - float(cen[1])
        mx = (c * eu + s * ev) * ia
        my = (-s * eu + c * ev) * ib
        r = math.hypot(mx, my)
        if abs(r - cfg.marker_offset_ratio) > cfg.marker_offset_tolerance:
            continue
        # spread along the radial and tangential directions
        rr = max(r, 1e-9)
        ex, ey = mx / rr, my / rr
        var_r = ex * ex * sxx + 2 * ex * ey * sxy + ey * ey * syy
        var_t = ey * ey * sxx - 2 * ex * ey * sxy + ex * ex * syy
        sr, st = math.sqrt(max(var_r, 0.0)), math.sqrt(max(var_t, 0.0))
        lo, hi = min(sr, st), max(sr, st)
        if hi > cfg.marker_max_spread * r_m or lo < cfg.marker_min_spread * r_m or (
                hi > cfg.marker_max_elongation * lo):
            continue
        best = min(best, abs(r - cfg.marker_offset_ratio))
    return best

def _measure_marker(roi: np.ndarray, mask: np.ndarray, white_mask: np.ndarray | None,
                    dark: float, ref: float, cfg: MeasureConfig, *, face: Ellipse,
                    inner: Ellipse | None = None) -> tuple[float, float] | None:
    """Grey-weighted centroid (u, v) of the marker blob (ROI coordinates), or None.

    Candidates are the mid-grey blobs of the black annulus (edge bands and the white disk
    excluded). A blob is the marker only if it has the painted marker's size and shape where
    the marker can be (:func:`_marker_like`): area within ``marker_area_range`` of
    π·(marker_radius_ratio)²·a·b, a compact round spot at ``marker_offset_ratio`` of the face's
    radius from the face's centre. The face's centre is the inner disk's where that was
    fitted, else the mid-plane centre ± the thickness offset (h/2)·s·sin β along the minor
    axis (the face seen is unknown), or the centre itself. ``face`` is the mid-plane ellipse
    (or the silhouette's), ROI coordinates. Frames where the marker would be thinner than
    ``marker_min_minor_px`` (near edge-on) report none.
    """
    r_m = cfg.marker_radius_ratio
    if r_m * face.b < cfg.marker_min_minor_px:
        return None
    annulus = mask
    if white_mask is not None:
        grown = cv2.dilate(white_mask, _disk(max(cfg.mask_erosion_px, 1)))
        annulus = cv2.bitwise_and(mask, cv2.bitwise_not(grown))
    level = dark + cfg.marker_level * (ref - dark)
    blob = cv2.bitwise_and((roi > level).view(np.uint8), annulus)
    # labels only (the stats' pass costs 5x the labelling); each blob's moments in one kernel
    n, labels = cv2.connectedComponents(blob, connectivity=8, ltype=cv2.CV_16U)
    if n < 2:
        return None
    moments = np.zeros((n, 10))
    _blob_moments(labels, moments)
    areas = moments[:, 5]
    if inner is not None:
        centres = [np.array([inner.cx, inner.cy])]
    else:
        ratio = face.axis_ratio
        d = 0.5 * cfg.coin_thickness_ratio * face.a * math.sqrt(max(1.0 - ratio * ratio, 0.0))
        mu, mv = -math.sin(face.theta), math.cos(face.theta)
        centres = [np.array([face.cx + sgn * d * mu, face.cy + sgn * d * mv])
                   for sgn in (0.0, 1.0, -1.0)]
    expect = math.pi * r_m * r_m * face.a * face.b
    lo_a = max(cfg.min_marker_area_px, cfg.marker_area_range[0] * expect)
    hi_a = cfg.marker_area_range[1] * expect
    best_k, best_score = -1, math.inf
    for k in range(1, n):
        if not lo_a <= areas[k] <= hi_a:
            continue
        score = _marker_like(moments[k], face, centres, cfg)
        if score < best_score:
            best_k, best_score = int(k), score
    if best_k < 0:
        return None
    u_lo, v_lo, u_hi, v_hi = (int(x) for x in moments[best_k, 6:10])
    x0, y0 = max(u_lo - 1, 0), max(v_lo - 1, 0)
    x1, y1 = min(u_hi + 2, roi.shape[1]), min(v_hi + 2, roi.shape[0])
    sel = cv2.dilate((labels[y0:y1, x0:x1] == best_k).astype(np.uint8), _disk(1)) > 0
    sel &= annulus[y0:y1, x0:x1] > 0
    wts = np.where(sel, np.clip(roi[y0:y1, x0:x1] - dark, 0, None), 0.0)
    total = float(wts.sum())
    if total <= 0:
        return None
    uu, vv = np.arange(x0, x1)[None, :], np.arange(y0, y1)[:, None]
    return float((wts * uu).sum() / total), float((wts * vv).sum() / total)


@kernel
def _blob_moments(labels: np.ndarray, out: np.ndarray) -> None:
    """Per label k ≥ 1 of a label image: out[k] = (mean u, mean v, covariance uu, vv, uv
    (population), pixel count, least u, least v, largest u, largest v), px; ``out`` starts
    at zero. Two passes: the means (and boxes) over the image, then the moments about the
    means over each label's box (its pixels in the same raster order as over the whole
    image: the same sums; a small blob's box is a fraction of the image)."""
    h, w = labels.shape
    for v in range(h):
        for u in range(w):
            k = labels[v, u]
            if k == 0:
                continue
            fu, fv = float(u), float(v)
            if out[k, 5] == 0.0:
                out[k, 6] = fu
                out[k, 7] = fv
                out[k, 8] = fu
                out[k, 9] = fv
            out[k, 0] += fu
            out[k, 1] += fv
            out[k, 5] += 1.0
            out[k, 6] = min(out[k, 6], fu)
            out[k, 7] = min(out[k, 7], fv)
            out[k, 8] = max(out[k, 8], fu)
            out[k, 9] = max(out[k, 9], fv)
    for k in range(1, out.shape[0]):
        if out[k, 5] > 0:
            out[k, 0] /= out[k, 5]
            out[k, 1] /= out[k, 5]
    for k in range(1, out.shape[0]):
        if out[k, 5] == 0.0:
            continue
        mu, mv = out[k, 0], out[k, 1]
        suu = 0.0
        svv = 0.0
        suv = 0.0
        for v in range(int(out[k, 7]), int(out[k, 9]) + 1):
            for u in range(int(out[k, 6]), int(out[k, 8]) + 1):
                if labels[v, u] != k:
                    continue
                du, dv = float(u) - mu, float(v) - mv
                suu += du * du
                svv += dv * dv
                suv += du * dv
        out[k, 2] = suu
        out[k, 3] = svv
        out[k, 4] = suv
    for k in range(1, out.shape[0]):
        if out[k, 5] > 0:
            out[k, 2] /= out[k, 5]
            out[k, 3] /= out[k, 5]
            out[k, 4] /= out[k, 5]
