"""Per-frame measurement: find the coin, its rim and painted inner disk as ellipses, the marker.

The pipeline for one grey image (all pure; no I/O):

1. **Threshold** the whole frame (global Otsu, or a local-mean adaptive threshold) into dark
   and light; the coin is black on a lighter background. With a background model of the
   static camera (:mod:`coinvision.measure.background`), the frame flattened against it
   (the backdrop's texture, clutter and uneven light divided out) is thresholded instead,
   and the rim's edges are found in it; steps 4–5 read the frame itself. With a tracking
   hint, a crop around the coin's predicted place at the crop's own Otsu level first
   (:func:`_find_coin_near`).
2. **Find the coin** among the dark components' outer outlines: not smaller than
   ``min_area_px``, not larger than ``max_area_fraction`` of the frame (background), not cut by
   the border (→ ``touches_border``), convex enough (solidity, → ``occluded_or_poor_fit``),
   darker than its surround by ``min_contrast`` (else ``no_coin``).
3. **Rim**: the outline's pixel points, moved along the normals of a first ellipse fit to the
   half-level crossing between the grey just inside (the coin's black, or the shaded rim
   band) and the local background level (sub-pixel, :mod:`coinvision.measure.subpixel`);
   fitted with OpenCV's direct fit; the thick coin's mid-plane ellipse; residual test (RMS,
   largest distance).
4. **Inner disk**: inside the coin's mask, white pixels above black + ``inner_level``·(white −
   black); the largest component, if big enough; its edge refined between the global white
   and black levels; fitted and tested likewise (a failure drops the disk: ``inner_missing``).
5. **Marker**: the mid-grey blob of the black annulus (edge bands excluded) that has the painted
   marker's size and round shape at its place on the face (not the rim band's crescent); its
   centroid weighted by grey level above black (sub-pixel).

6. **The fits' errors**: every fit's rms and covariance (exact orthogonal distances) and,
   with ``fit_method="refined"``, the refinement of the fit that carries the normal, for many
   frames at once (:func:`_apply_refinements`, :mod:`coinvision.geometry.ellipse_batch`).

Everything after step 1 works on a small region of interest around the coin. Ellipses follow
docs/conventions.md §1: (u, v) px, origin at the top-left pixel's centre, a ≥ b, θ ∈ [0, π) from +u
toward
+v.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse, EllipseFit, FitFailure
from coinvision.geometry.ellipse_batch import complete_fits
from coinvision.measure import _fit
from coinvision.measure.background import BackgroundModel
from coinvision.measure.config import DEFAULT_CONFIG, MeasureConfig
from coinvision.measure.subpixel import (
    ellipse_normals,
    ellipse_residuals,
    half_level_crossings,
    profile_offsets,
    refine_edge_points,
    sample_profiles,
)
from coinvision.measure.types import REJECTING_FLAGS, FrameMeasurement

logger = logging.getLogger(__name__)

_KERNELS: dict[int, np.ndarray] = {}


def _kernel(r: int) -> np.ndarray:
    k = _KERNELS.get(r)
    if k is None:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        _KERNELS[r] = k
    return k


def _grey(image: np.ndarray, bit_depth: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(8-bit image for segmentation, image on the 8-bit scale for sampling).

    A ``uint16`` image is scaled by its real range, 0 .. 2**bits − 1 → 0 .. 255 (12-bit data in
    16-bit words is not divided by 257): ``bits`` is ``bit_depth`` (the file's, from the
    reader) or, if not given or too small for the image, the smallest of 10, 12, 14, 16 bits
    that holds the image's maximum. The sampled image keeps the full precision (float32)."""
    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] == 1:
            img = img[:, :, 0]
        else:
            code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            if img.dtype not in (np.uint8, np.uint16):
                img = img.astype(np.float32)
            img = cv2.cvtColor(img, code)
    if img.ndim != 2:
        raise ValueError(f"expected a 2-D grey image, got shape {img.shape}")
    if img.dtype == np.uint8:
        return img, img
    if img.dtype == np.uint16:
        top = int(img.max()) if img.size else 0
        bits = bit_depth if bit_depth is not None and top < (1 << bit_depth) else _bits_for(top)
        scaled = img.astype(np.float32) * np.float32(255.0 / ((1 << bits) - 1))
    else:
        scaled = img.astype(np.float32)
        if scaled.size and float(scaled.max()) <= 1.0:
            scaled *= 255.0
    g8 = np.clip(scaled + 0.5, 0, 255).astype(np.uint8)
    return g8, scaled


def _bits_for(top: int) -> int:
    """The smallest of 10, 12, 14, 16 bits whose range holds ``top``."""
    for b in (10, 12, 14):
        if top < (1 << b):
            return b
    return 16


_GREYS = np.arange(256, dtype=np.float64)


def _levels(g8: np.ndarray) -> tuple[int, float, float]:
    """Otsu's threshold of an 8-bit frame and its two class means (dark ≤ t < light)."""
    hist = cv2.calcHist([g8], [0], None, [256], [0, 256]).ravel().astype(np.float64)
    return _otsu_hist(hist)


def _otsu_hist(hist: np.ndarray) -> tuple[int, float, float]:
    """Otsu's threshold of a 256-bin grey histogram (counts) and its two class means."""
    p = hist / max(hist.sum(), 1.0)
    w0 = np.cumsum(p)
    mu = np.cumsum(p * _GREYS)
    mu_t = mu[-1]
    w1 = 1.0 - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu_t * w0 - mu) ** 2 / (w0 * w1)
    between[~np.isfinite(between)] = -1.0
    t = int(np.argmax(between))
    if w0[t] <= 0 or w1[t] <= 0:
        return t, float(mu_t), float(mu_t)
    return t, float(mu[t] / w0[t]), float((mu_t - mu[t]) / w1[t])


def _segment(g8: np.ndarray, cfg: MeasureConfig, thr: int) -> np.ndarray:
    """Binary image, 255 where dark."""
    if cfg.threshold == "otsu":
        _, binary = cv2.threshold(g8, thr, 255, cv2.THRESH_BINARY_INV)
        return binary
    block = cfg.adaptive_block_px or (min(g8.shape) // 2) | 1
    block = max(block, 3)
    return cv2.adaptiveThreshold(g8, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                                 block, cfg.adaptive_offset)


def _mode(hist: np.ndarray, lo: int, hi: int, half: int = 8) -> float:
    """Grey level of the highest peak of ``hist`` in bins [lo, hi), refined by the mean of the
    bins within ±half of it."""
    lo, hi = max(lo, 0), min(hi, 256)
    if hi <= lo:
        return float("nan")
    k = lo + int(np.argmax(hist[lo:hi]))
    a, b = max(k - half, 0), min(k + half + 1, 256)
    w = hist[a:b]
    tot = float(w.sum())
    return float((w * np.arange(a, b)).sum() / tot) if tot > 0 else float(k)


def _pick_coin(contours: Any, shape: tuple[int, int], cfg: MeasureConfig, *,
               window: tuple[int, int, int, int] | None = None
               ) -> tuple[np.ndarray | None, str, str]:
    """The coin's outline among dark components: (contour or None, flag, reason).

    ``window`` (u0, v0, u1, v1): the contours were found in that crop of the frame (image
    coordinates); a component touching the crop's edge counts as cut by the border.
    """
    h_img, w_img = shape
    bu0, bv0, bu1, bv1 = window if window is not None else (0, 0, w_img, h_img)
    max_area = cfg.max_area_fraction * h_img * w_img
    solid: list[tuple[float, np.ndarray]] = []
    poor: list[tuple[float, np.ndarray, float]] = []
    border: list[float] = []
    for c in contours:
        if len(c) < 8:
            continue
        area = cv2.contourArea(c)
        if area < cfg.min_area_px or area > max_area:
            continue
        x, y, w, h = cv2.boundingRect(c)
        if x <= bu0 or y <= bv0 or x + w >= bu1 or y + h >= bv1:
            border.append(area)
            continue
        hull = cv2.contourArea(cv2.convexHull(c))
        solidity = area / hull if hull > 0 else 0.0
        if solidity >= cfg.min_solidity:
            solid.append((area, c))
        else:
            poor.append((area, c, solidity))
    if solid:
        return max(solid, key=lambda s: s[0])[1], "", ""
    if poor:
        area, c, sol = max(poor, key=lambda s: s[0])
        return c, "occluded_or_poor_fit", f"coin outline solidity {sol:.3f} < {cfg.min_solidity}"
    if border:
        return None, "touches_border", (f"dark component of {max(border):.0f} px² "
                                        "cut by the image border")
    return None, "no_coin", "no dark component of plausible size"


def _find_coin_near(g8: np.ndarray, cfg: MeasureConfig, hint: Ellipse, *,
                    cap: int | None = None) -> tuple[np.ndarray, int, float, float] | None:
    """The coin's outline found in a crop around ``hint``, with the crop's Otsu levels.

    The crop of half-size a·(1 + h/ρ + hint_margin) + hint_pad_px about the hint's centre
    holds the whole silhouette of a coin of that major axis a whatever its tilt. It is
    thresholded at its own Otsu level (the coin and its near surround: the same two grey
    classes as the frame's, without the cost of the whole frame's histogram), and its
    outline kept if it is a solid component clear of the crop's edges whose extent fits the
    hint's major axis. Returns (outline in image coordinates, threshold, dark and light
    class means), or None (coin moved, lost, cut, occluded, too little contrast, several
    candidates, or an adaptive threshold): then the whole frame is searched.
    """
    if cfg.threshold != "otsu" or not hint.a > 0:
        return None
    h_img, w_img = g8.shape
    r = hint.a * (1.0 + cfg.coin_thickness_ratio + cfg.hint_margin) + cfg.hint_pad_px
    u0, v0 = max(int(hint.cx - r), 0), max(int(hint.cy - r), 0)
    u1, v1 = min(int(hint.cx + r) + 2, w_img), min(int(hint.cy + r) + 2, h_img)
    if not (u1 - u0 >= 8 and v1 - v0 >= 8 and (u1 - u0) * (v1 - v0) < 0.5 * h_img * w_img):
        return None
    crop = g8[v0:v1, u0:u1]
    thr, binary = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    if cap is not None and thr > cap:
        thr, binary = cv2.threshold(crop, cap, 255, cv2.THRESH_BINARY_INV)
    dark_mean = cv2.mean(crop, binary)[0]
    light_mean = cv2.mean(crop, cv2.bitwise_not(binary))[0]
    if light_mean - dark_mean < cfg.min_contrast:
        return None
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                   offset=(u0, v0))
    cnt, flag, _ = _pick_coin(contours, (h_img, w_img), cfg, window=(u0, v0, u1, v1))
    if cnt is None or flag:
        return None
    _, _, w, h = cv2.boundingRect(cnt)
    if max(w, h) < cfg.hint_min_extent * 2.0 * hint.a:
        return None
    return cnt, int(thr), dark_mean, light_mean


def _find_coin(g8: np.ndarray, cfg: MeasureConfig, thr: int
               ) -> tuple[np.ndarray | None, str, str]:
    """The coin's outline in the whole frame (image coordinates), its flag and reason (see
    :func:`_pick_coin`)."""
    binary = _segment(g8, cfg, thr)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return _pick_coin(contours, g8.shape, cfg)


def _residual_check_ellipse(e: Ellipse, pts: np.ndarray, cfg: MeasureConfig, what: str) -> str:
    """:func:`_residual_check` for a bare ellipse: the RMS from the same first-order distances."""
    r = ellipse_residuals(e, pts)
    rms = math.sqrt(float(r @ r) / max(len(r), 1))
    if rms > cfg.max_rms_px:
        return f"{what} rms {rms:.2f} px > {cfg.max_rms_px}"
    worst = float(np.max(np.abs(r)))
    if worst > cfg.max_residual_px:
        return f"{what} largest residual {worst:.2f} px > {cfg.max_residual_px}"
    return ""


def _inliers(e: Ellipse, pts: np.ndarray, cfg: MeasureConfig) -> np.ndarray:
    """Which points lie within 3 robust σ (1.4826·MAD, at least ``max_rms_px``) of ``e``."""
    r = ellipse_residuals(e, pts)
    sig = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    return np.abs(r) <= max(3.0 * sig, cfg.max_rms_px)


def _first_ellipse(pts: np.ndarray, method: str = "direct") -> Ellipse | None:
    """OpenCV's direct (or AMS) fit of ≥ 6 points (u, v), px, or None where it finds none."""
    if len(pts) < 6:
        return None
    fitter = cv2.fitEllipseDirect if method == "direct" else cv2.fitEllipseAMS
    try:
        return _fit.cv2_box_to_ellipse(fitter(pts.astype(np.float32)))
    except cv2.error:
        return None


def _refine(roi: np.ndarray, pts: np.ndarray, inside: float, outside: float | None,
            cfg: MeasureConfig) -> np.ndarray | None:
    """Sub-pixel edge points (ROI coordinates) from pixel contour points, or None."""
    e0 = _first_ellipse(pts)
    if e0 is None:
        return None
    normals = ellipse_normals(e0, pts)
    refined, keep = refine_edge_points(
        roi, pts, normals, inside, outside, half_width=cfg.profile_half_width_px,
        step=cfg.profile_step_px, min_contrast=cfg.min_contrast)
    if keep.mean() < 0.5:
        return None
    return refined


def _refine_local_inside(roi: np.ndarray, pts: np.ndarray, dark: float, cfg: MeasureConfig,
                         *, from_pixels: bool = False) -> np.ndarray | None:
    """Second sub-pixel pass of the rim with the grey level just inside each edge point.

    Where the shaded rim band of a thick coin forms the silhouette's edge, the inside of the
    edge is the band's grey (up to ~110), not the face's black: the half level between black
    and the background then lies inside the true edge and shrinks the ellipse on that side.
    The inside level is sampled ``rim_inside_offset_px`` inside each first-pass point; where
    it exceeds black by more than ``rim_band_min_step`` of the edge's contrast it replaces
    black, and the crossing is found again. With ``from_pixels`` the points are the pixel
    outline's (which sits ≈ ½ px inside the edge, docs/conventions.md §6) and this is the only pass:
    the
    inside level is sampled ½ px less deep, the same distance from the edge.
    """
    e1 = _first_ellipse(pts)
    if e1 is None:
        return None
    normals = ellipse_normals(e1, pts)
    off = cfg.rim_inside_offset_px - (0.5 if from_pixels else 0.0)
    hw = cfg.profile_half_width_px
    offsets = profile_offsets(hw, cfg.profile_step_px)
    n_off = len(offsets)
    # one remap: two inside samples, the profile, three outside samples
    samples = np.concatenate((np.float32([-off, -off - 0.5]), offsets,
                              np.float32([hw + 1.0, hw + 1.25, hw + 1.5])))
    pts32 = pts.astype(np.float32)
    nrm32 = normals.astype(np.float32)
    prof = sample_profiles(roi, pts32, nrm32, samples)
    inside = 0.5 * (prof[:, 0] + prof[:, 1])
    outside = 0.5 * (prof[:, -3] + prof[:, -1])
    # only where the inside is clearly brighter than black (the band), not the blur's tail
    band = inside - dark > cfg.rim_band_min_step * np.abs(prof[:, -2] - dark)
    inside = np.where(band, np.maximum(inside, dark), dark)
    pos, keep = half_level_crossings(prof[:, 2:2 + n_off], offsets, inside, outside,
                                     min_contrast=cfg.min_contrast)
    if keep.mean() < 0.5:
        return None
    return (pts32 + nrm32 * pos[:, None])[keep].astype(np.float64)


def midplane_points(points: np.ndarray, ellipse: Ellipse, half_thickness_ratio: float
                    ) -> np.ndarray:
    """Un-thicken a coin's silhouette outline: map its points onto the mid-plane ellipse.

    The silhouette of a cylinder (radius ρ, thickness h) seen orthographically is the
    mid-plane ellipse ⊕ a segment of half-length L/2 = (h/2ρ)·a·sin β along the minor axis
    m̂ (cos β = b/a). A point p of that outline maps to p − clip((p − c)·m̂, −L/2, L/2)·m̂:
    points on the two elliptical arcs move back by L/2, points on the flat sides onto the
    ends of the major axis.

    Parameters
    ----------
    points : numpy.ndarray, (n, 2)
        Outline points (u, v), px.
    ellipse : Ellipse
        Current estimate of the mid-plane ellipse (docs/conventions.md §1).
    half_thickness_ratio : float
        h/(2ρ).
    """
    c = ellipse.axis_ratio
    half = half_thickness_ratio * ellipse.a * math.sqrt(max(1.0 - c * c, 0.0))
    m = np.array([-math.sin(ellipse.theta), math.cos(ellipse.theta)])
    t = (points - (ellipse.cx, ellipse.cy)) @ m
    np.minimum(np.maximum(t, -half, out=t), half, out=t)
    return points - t[:, None] * m


def _midplane_ellipse(pts: np.ndarray, start: Ellipse, cfg: MeasureConfig) -> Ellipse | None:
    """The mid-plane ellipse by fixed-point iteration of direct fits (ROI coordinates).

    Each step un-thickens the outline with the last estimate (:func:`midplane_points`) and
    fits it directly (``cv2.fitEllipseDirect``); the map contracts by ≈ h/ρ per step. Stops
    when no parameter moves by more than ``midplane_tol_px`` (θ counted as a·Δθ, px), or after
    ``midplane_iterations`` steps.
    """
    k2 = 0.5 * cfg.coin_thickness_ratio
    # start: the silhouette's minor axis is the mid-plane's plus the half-length L/2 of the
    # thickness segment (the major axis is the same), L/2 taken at the silhouette's b/a
    c = start.axis_ratio
    half = k2 * start.a * math.sqrt(max(1.0 - c * c, 0.0))
    e = Ellipse(start.cx, start.cy, start.a, max(start.b - half, 0.5 * start.b), start.theta)
    for _ in range(cfg.midplane_iterations):
        e1 = _first_ellipse(midplane_points(pts, e, k2))
        if e1 is None or not e1.b > 0:
            return None
        d_th = abs(math.remainder(e1.theta - e.theta, math.pi)) * e1.a
        moved = max(abs(e1.cx - e.cx), abs(e1.cy - e.cy), abs(e1.a - e.a), abs(e1.b - e.b), d_th)
        e = e1
        if moved < cfg.midplane_tol_px:
            break
    return e


def _shift_ellipse(e: Ellipse, du: float, dv: float) -> Ellipse:
    return Ellipse(e.cx + du, e.cy + dv, e.a, e.b, e.theta)


def _shift(f: EllipseFit, du: float, dv: float) -> EllipseFit:
    return EllipseFit(_shift_ellipse(f.ellipse, du, dv), f.rms, f.cov, f.n_points, f.method)


def measure_frame(image: np.ndarray | None, config: MeasureConfig = DEFAULT_CONFIG, *,
                  frame: int = 0, t: float = 0.0, hint: Ellipse | None = None,
                  bit_depth: int | None = None,
                  background: BackgroundModel | None = None) -> FrameMeasurement:
    """Measure the coin in one grey frame.

    Parameters
    ----------
    image : numpy.ndarray or None
        Grey (or BGR) image, rows = v, columns = u (docs/conventions.md §1); ``uint8``, ``uint16``
        (scaled
        by its real range: ``bit_depth``, or the smallest of 10, 12, 14, 16 bits holding its
        maximum) or float (0–255; 0–1 if its maximum is ≤ 1). None: an unreadable frame.
    config : MeasureConfig
        Tuning parameters.
    frame, t : int, float
        Frame index and time (s), copied into the result.
    hint : Ellipse, optional
        Where the coin is expected (e.g. its rim in the previous frame, moved on by its
        velocity; image px, docs/conventions.md §1). The coin is looked for in a crop around it
        first, and
        in the whole frame if it is not found whole there. The result is the same as without
        a hint, except that among several plausible dark objects the one at the hint is
        taken rather than the largest.
    bit_depth : int, optional
        Significant bits of a ``uint16`` image (12 for a 12-bit camera); None: inferred from
        the image's maximum.
    background : BackgroundModel, optional
        The static camera's background (:mod:`coinvision.measure.background`): the coin and
        its rim are then found in the frame flattened against it (textured, cluttered or
        unevenly lit backdrops); the painted disk and the marker in the frame itself.

    Returns
    -------
    FrameMeasurement
        ``rim`` and ``inner`` ellipse fits (docs/conventions.md §1: px, a ≥ b, θ ∈ [0, π) from +u
        toward
        +v) or None, ``marker_uv`` (px) or None, ``heads_visible``, ``flags`` and ``reason``.
        A frame with a rejecting flag (no_coin, touches_border, occluded_or_poor_fit,
        unreadable) has no rim and no inner fit.
    """
    m, jobs, _ = _measure(image, config, frame, t, hint, bit_depth, background)
    return _apply_refinements([(m, jobs)])[0]


class _Job(NamedTuple):
    """A fit to finish before a frame's measurement is complete (:func:`_apply_refinements`).

    ``name`` is the FrameMeasurement field; ``points`` and ``ellipse`` (OpenCV's ``method``
    fit of them) are in ROI coordinates, whose origin is (x0, y0) in the frame.
    """

    name: str
    points: np.ndarray
    ellipse: Ellipse
    method: str
    refine: bool
    x0: float
    y0: float


def _measure(image: np.ndarray | None, cfg: MeasureConfig, frame: int, t: float,
             hint: Ellipse | None, bit_depth: int | None = None,
             background: BackgroundModel | None = None
             ) -> tuple[FrameMeasurement, list[_Job], Ellipse | None]:
    """:func:`_measure_once`; against a background model, a frame rejected as a poor fit is
    measured again with the coin's black looked for below half the flattened backdrop's level
    (a cast shadow darkens the backdrop by up to about half, and at Otsu's level it can join
    the coin's outline). Only where that second pass is not rejected does it replace the
    first (it sits the pixel outline deeper inside the edge, which the sub-pixel pass
    mostly but not wholly undoes: ~0.05 px)."""
    out = _measure_once(image, cfg, frame, t, hint, bit_depth, background)
    if background is not None and "occluded_or_poor_fit" in out[0].flags:
        again = _measure_once(image, cfg, frame, t, hint, bit_depth, background,
                              cap=int(0.5 * background.level))
        if not again[0].flags & REJECTING_FLAGS:
            return again
    return out


def _measure_once(image: np.ndarray | None, cfg: MeasureConfig, frame: int, t: float,
                  hint: Ellipse | None, bit_depth: int | None = None,
                  background: BackgroundModel | None = None, cap: int | None = None
                  ) -> tuple[FrameMeasurement, list[_Job], Ellipse | None]:
    """:func:`measure_frame` up to its fits: the measurement without them, the fits to make
    (:func:`_apply_refinements`) and the rim's algebraic ellipse in the frame (or None for a
    rejected frame, which has no jobs). With ``background`` the coin and its rim are found in
    the frame flattened against it (:meth:`BackgroundModel.flatten`); the inner disk and the
    marker are read in the frame itself."""
    if image is None:
        return FrameMeasurement(frame, t, flags=frozenset({"unreadable"}),
                                reason="no image (frame could not be read)"), [], None
    g8, gs = _grey(image, bit_depth)
    face8, face_gs = g8, gs      # the coin's face is read in the frame itself
    if background is not None:   # find the coin and its rim against the static background
        g8, gs = background.flatten(gs)
    near = _find_coin_near(g8, cfg, hint, cap=cap) if hint is not None else None
    if near is not None:
        cnt, thr, dark_mean, light_mean = near
    else:
        if hint is not None:
            logger.debug("coin not found whole near the hint; searching the whole frame")
        thr, dark_mean, light_mean = _levels(g8)
        if cap is not None and thr > cap:
            thr = cap
        if light_mean - dark_mean < cfg.min_contrast:
            return FrameMeasurement(frame, t, flags=frozenset({"no_coin"}),
                                    reason=f"no dark object: grey classes {dark_mean:.0f} and "
                                           f"{light_mean:.0f} differ by < {cfg.min_contrast}"
                                    ), [], None
        cnt, flag, reason = _find_coin(g8, cfg, thr)
        if cnt is None or flag:
            return FrameMeasurement(frame, t, flags=frozenset({flag}), reason=reason), [], None

    # region of interest around the coin
    h_img, w_img = g8.shape
    x, y, w, h = cv2.boundingRect(cnt)
    m = math.ceil(cfg.profile_half_width_px) + 2
    x0, y0 = max(x - m, 0), max(y - m, 0)
    x1, y1 = min(x + w + m, w_img), min(y + h + m, h_img)
    roi = np.ascontiguousarray(gs[y0:y1, x0:x1], dtype=np.float32)
    roi8 = g8[y0:y1, x0:x1]
    pts = cnt[:, 0, :].astype(np.float64) - (x0, y0)
    mask = np.zeros(roi8.shape, np.uint8)
    cv2.drawContours(mask, [cnt - np.array([x0, y0], np.int32)], -1, 255, -1)
    eroded = cv2.erode(mask, _kernel(cfg.mask_erosion_px)) if cfg.mask_erosion_px else mask
    if cv2.countNonZero(eroded) < 20:
        eroded = mask
    hist = cv2.calcHist([roi8], [0], eroded, [256], [0, 256]).ravel()
    dark_top = thr + 1 if cfg.threshold == "otsu" else int(0.5 * (dark_mean + light_mean))
    dark = _mode(hist, 0, dark_top)
    rim_roi, rim_dark = roi, dark
    if background is not None:   # the face: the frame's own grey levels
        roi = np.ascontiguousarray(face_gs[y0:y1, x0:x1], dtype=np.float32)
        roi8 = face8[y0:y1, x0:x1]
        hist = cv2.calcHist([roi8], [0], eroded, [256], [0, 256]).ravel()
        dark = _mode(hist, 0, dark_top)

    # rim: one sub-pixel pass from the pixel outline (with the level just inside each point)
    if not cfg.subpixel:
        rim_pts = pts
    elif cfg.rim_local_inside:
        rim_pts = _refine_local_inside(rim_roi, pts, rim_dark, cfg, from_pixels=True)
    else:
        rim_pts = _refine(rim_roi, pts, rim_dark, None, cfg)
    if rim_pts is None:
        return _rejected(frame, t, "rim edge not found along most of the outline")
    # The fits here are OpenCV's algebraic ones (bare ellipses); their rms and covariance,
    # and with fit_method "refined" the refinement of the fit that carries the frame's normal
    # (and, near edge-on, of the silhouette's), follow for many frames at once
    # (_apply_refinements).
    refine = cfg.fit_method == "refined"
    rim = _first_ellipse(rim_pts)
    if rim is None:
        return _rejected(frame, t, "rim fit failed: no ellipse through the edge points")
    refine_rim = refine and (cfg.refine_all or rim.axis_ratio < cfg.refine_rim_below_ratio)
    flags: set[str] = set()
    reasons: list[str] = []
    ratio = rim.axis_ratio
    if ratio < cfg.edge_on_ratio:
        flags.add("edge_on")
    elif ratio > cfg.face_on_ratio:
        flags.add("face_on")
    # residual test: against the thick silhouette's model where the thickness is known
    plane: Ellipse = rim
    mid_pts: np.ndarray | None = None
    if cfg.coin_thickness_ratio > 0 and "edge_on" not in flags:
        e_mid = _midplane_ellipse(rim_pts, rim, cfg)
        if e_mid is not None:
            plane = e_mid
            mid_pts = midplane_points(rim_pts, e_mid, 0.5 * cfg.coin_thickness_ratio)
    if background is not None:
        # Against a textured backdrop the rim band can match the backdrop behind it (a grey
        # band over a dark grain): there the outline cuts into the coin. Those points are
        # dropped (twice, each time against the ellipse of the rest) if most remain.
        n0 = len(rim_pts)
        for _ in range(2):
            ok = _inliers(plane, mid_pts if mid_pts is not None else rim_pts, cfg)
            if ok.all() or ok.sum() < 0.6 * n0:
                break
            rim_pts = rim_pts[ok]
            e1 = _first_ellipse(rim_pts)
            if e1 is None:
                return _rejected(frame, t, "rim fit failed: no ellipse through the edge points")
            rim = plane = e1
            mid_pts = None
            if cfg.coin_thickness_ratio > 0 and "edge_on" not in flags:
                e_mid = _midplane_ellipse(rim_pts, rim, cfg)
                if e_mid is not None:
                    plane = e_mid
                    mid_pts = midplane_points(rim_pts, e_mid, 0.5 * cfg.coin_thickness_ratio)
    why = (_residual_check_ellipse(plane, mid_pts, cfg, "rim (mid-plane)")
           if mid_pts is not None else _residual_check_ellipse(rim, rim_pts, cfg, "rim"))
    if why:
        return _rejected(frame, t, why)

    # inner disk: white inside the coin's (eroded) mask
    inner: Ellipse | None = None
    inner_pts: np.ndarray | None = None
    white_mask: np.ndarray | None = None
    white = float("nan")
    lo_white = math.ceil(dark + cfg.min_contrast)
    n_bright = float(hist[lo_white:].sum())
    if n_bright >= cfg.min_inner_area_fraction * rim.area:
        white_est = _mode(hist, lo_white, 256)
        least_white = dark + cfg.min_white_fraction * (light_mean - dark)
        if white_est < least_white:  # e.g. the shaded rim band of a thick coin near edge-on
            reasons.append(f"brightest level inside the coin ({white_est:.0f}) is not the "
                           f"painted white (< {least_white:.0f})")
        else:
            t_in = dark + cfg.inner_level * (white_est - dark)
            white_mask = cv2.bitwise_and(
                cv2.threshold(roi8, t_in, 255, cv2.THRESH_BINARY)[1], eroded)
            inner, inner_pts, why, white = _measure_inner(roi, white_mask, dark, white_est,
                                                          rim, cfg, plane=plane)
            if why:
                reasons.append(why)
    else:
        reasons.append("no white inside the coin")
    if inner is None:
        flags.add("inner_missing")
        white_mask = None

    # marker: a mid-grey blob in the black annulus
    ref = white if inner is not None else light_mean
    marker = _measure_marker(roi, eroded, white_mask, dark, ref, cfg, face=plane, inner=inner)

    # the fits to finish; refined: the ellipse that carries the normal (the inner disk's;
    # where there is none the mid-plane's, else the silhouette's), the near edge-on rim's
    carrier = refine and (inner is None or cfg.refine_all)
    jobs: list[_Job] = []
    if mid_pts is not None:          # plane: the direct fit of the mid-plane points (to tol)
        jobs.append(_Job("rim_mid", mid_pts, plane, "direct", carrier, x0, y0))
    if carrier and (mid_pts is None or cfg.refine_all):
        refine_rim = True
    jobs.append(_Job("rim", rim_pts, rim, "direct", refine_rim, x0, y0))
    if inner is not None and inner_pts is not None:
        jobs.append(_Job("inner", inner_pts, inner, _inner_method(cfg), refine, x0, y0))

    heads: bool | None
    if inner is not None or marker is not None:
        heads = True
    elif "edge_on" in flags:
        heads = None
    else:
        heads = False
    marker_uv = None if marker is None else (marker[0] + x0, marker[1] + y0)
    m = FrameMeasurement(frame, t, marker_uv=marker_uv, heads_visible=heads,
                         flags=frozenset(flags), reason="; ".join(reasons))
    return m, jobs, _shift_ellipse(rim, x0, y0)


def _rejected(frame: int, t: float, reason: str
              ) -> tuple[FrameMeasurement, list[_Job], None]:
    return FrameMeasurement(frame, t, flags=frozenset({"occluded_or_poor_fit"}),
                            reason=reason), [], None


def _inner_method(cfg: MeasureConfig) -> str:
    """The inner disk's algebraic fit: AMS (nearest maximum likelihood, docs/conventions.md §6)
    where it is
    refined afterwards, else the direct fit."""
    return "ams" if cfg.fit_method == "refined" else "direct"


def _apply_refinements(items: list[tuple[FrameMeasurement, list[_Job]]]
                       ) -> list[FrameMeasurement]:
    """The measurements with their fits: every job's rms and covariance, refined where asked.

    All frames' jobs at once (:func:`~coinvision.geometry.ellipse_batch.complete_fits`):
    the orthogonal-distance refinement (``method="refined"``) for those to refine, the
    algebraic fit's exact rms and covariance for the others and for a refinement that
    fails. A frame whose rim then has no fit is rejected (``occluded_or_poor_fit``); an
    inner disk without one is dropped (``inner_missing``).
    """
    flat = [(i, job) for i, (_, jobs) in enumerate(items) for job in jobs]
    fits: dict[tuple[int, str], EllipseFit | FitFailure] = {}
    if flat:
        done = complete_fits([j.points for _, j in flat], [j.ellipse for _, j in flat],
                             [j.method for _, j in flat], [j.refine for _, j in flat])
        for (i, j), f in zip(flat, done):
            fits[i, j.name] = f
    out = []
    for i, (m, jobs) in enumerate(items):
        if not jobs:
            out.append(m)
            continue
        done = {j.name: _shift(f, j.x0, j.y0) if f else f
                for j in jobs for f in [fits[i, j.name]]}
        rim = done.get("rim")
        if not rim:
            out.append(FrameMeasurement(m.frame, m.t, flags=frozenset({"occluded_or_poor_fit"}),
                                        reason=f"rim fit failed: {getattr(rim, 'reason', '')}"))
            continue
        flags, reason, heads = m.flags, m.reason, m.heads_visible
        inner = done.get("inner") or None
        if "inner" in done and inner is None:
            flags = flags | {"inner_missing"}
            reason = "; ".join(filter(None, (reason,
                                             f"inner fit failed: {done['inner'].reason}")))
            if m.marker_uv is None:
                heads = None if "edge_on" in flags else False
        out.append(dataclasses.replace(m, rim=rim, inner=inner, rim_mid=done.get("rim_mid") or None,
                                       flags=flags, reason=reason, heads_visible=heads))
    return out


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


def _marker_like(uu: np.ndarray, vv: np.ndarray, face: Ellipse, centres: list[np.ndarray],
                 cfg: MeasureConfig) -> float:
    """How far a blob's pixels (u, v) are from the painted marker's shape, or inf if not one.

    In the face's normalised coordinates (x/a along the major axis, y/b along the minor,
    about a candidate face centre), the marker is a disk of radius ``marker_radius_ratio``
    centred at ``marker_offset_ratio`` from the centre: its pixels have a mean radius near
    the offset and a spread (standard deviation per axis) of about half the radius, the same
    along and across the radius. A piece of the rim band of a thick coin (a thin crescent
    along the silhouette) is too thin across and too elongated. Returns the
    smallest |radius − offset| over the candidate centres among those that pass.

    The pixels' mean and (population) covariance are taken once; each centre's normalised
    mean and the spreads along any direction follow from them linearly.
    """
    mu_u, mu_v = float(uu.mean()), float(vv.mean())
    du, dv = uu - mu_u, vv - mu_v
    cuu, cvv, cuv = float(du @ du) / len(du), float(dv @ dv) / len(dv), float(du @ dv) / len(du)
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
        grown = cv2.dilate(white_mask, _kernel(max(cfg.mask_erosion_px, 1)))
        annulus = cv2.bitwise_and(mask, cv2.bitwise_not(grown))
    level = dark + cfg.marker_level * (ref - dark)
    blob = cv2.bitwise_and((roi > level).view(np.uint8), annulus)
    # labels only (the stats' pass costs 5x the labelling); areas by counting the labels
    n, labels = cv2.connectedComponents(blob, connectivity=8, ltype=cv2.CV_16U)
    if n < 2:
        return None
    nz = cv2.findNonZero(blob)
    if nz is None:
        return None
    nz = nz.reshape(-1, 2)
    us, vs = nz[:, 0], nz[:, 1]
    lab = labels[vs, us]
    areas = np.bincount(lab, minlength=n)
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
    cand = np.flatnonzero((areas >= lo_a) & (areas <= hi_a))
    cand = cand[cand > 0]
    if not cand.size:
        return None
    best_k, best_score = -1, math.inf
    best_uv: tuple[np.ndarray, np.ndarray] | None = None
    for k in cand:
        sel = lab == k
        uu, vv = us[sel], vs[sel]
        score = _marker_like(uu.astype(float), vv.astype(float), face, centres, cfg)
        if score < best_score:
            best_k, best_score, best_uv = int(k), score, (uu, vv)
    if best_uv is None:
        return None
    uu, vv = best_uv
    x0, y0 = max(int(uu.min()) - 1, 0), max(int(vv.min()) - 1, 0)
    x1, y1 = min(int(uu.max()) + 2, roi.shape[1]), min(int(vv.max()) + 2, roi.shape[0])
    sel = cv2.dilate((labels[y0:y1, x0:x1] == best_k).astype(np.uint8), _kernel(1)) > 0
    sel &= annulus[y0:y1, x0:x1] > 0
    wts = np.where(sel, np.clip(roi[y0:y1, x0:x1] - dark, 0, None), 0.0)
    total = float(wts.sum())
    if total <= 0:
        return None
    vv, uu = np.mgrid[y0:y1, x0:x1]
    return float((wts * uu).sum() / total), float((wts * vv).sum() / total)


def _predict(track: list[tuple[int, Ellipse]], frame: int) -> Ellipse | None:
    """Where the coin should be in ``frame``: the last rim, moved on by the last velocity."""
    if not track:
        return None
    k1, e1 = track[-1]
    if len(track) < 2:
        return e1
    k0, e0 = track[-2]
    if k1 <= k0:
        return e1
    f = (frame - k1) / (k1 - k0)
    return Ellipse(e1.cx + f * (e1.cx - e0.cx), e1.cy + f * (e1.cy - e0.cy), e1.a, e1.b,
                   e1.theta)


PointMap = Callable[[np.ndarray, int, str], np.ndarray]
"""(points (n, 2) frame px, frame index, fit name ``rim``/``rim_mid``/``inner``/``marker``) →
the points (n, 2) in the coordinates the ellipses are fitted in."""


def _in_ideal_image(m: FrameMeasurement, jobs: list[_Job], point_map: PointMap
                    ) -> tuple[FrameMeasurement, list[_Job]]:
    """The frame's edge points (and marker) moved by ``point_map`` (e.g. a lens's
    undistortion) just before they are fitted; each algebraic fit is redone on the moved
    points. The images are not resampled."""
    out = []
    for j in jobs:
        pts = point_map(np.add(j.points, (j.x0, j.y0)), m.frame, j.name) - (j.x0, j.y0)
        ell = _first_ellipse(pts, j.method)
        if ell is not None:
            out.append(j._replace(points=pts, ellipse=ell))
    if m.marker_uv is not None:
        m = dataclasses.replace(m, marker_uv=tuple(float(x) for x in
                                                   point_map(np.array([m.marker_uv]),
                                                             m.frame, "marker")[0]))
    return m, out


def measure_frames(frames: Iterable[Any], config: MeasureConfig = DEFAULT_CONFIG, *,
                   track: bool = True, point_map: PointMap | None = None,
                   background: BackgroundModel | None = None) -> list[FrameMeasurement]:
    """Measure every frame of a sequence (the batch wrapper of :func:`measure_frame`).

    Parameters
    ----------
    frames : iterable of Frame
        Objects with ``index``, ``t``, ``image`` (None if unreadable) and optionally
        ``source`` and ``error`` (``coinvision.ingest.frames.Frame``).
    config : MeasureConfig
    track : bool
        Pass each frame the coin's predicted place as ``hint`` (the last two usable frames'
        rims, extrapolated), so that the coin is looked for in a small crop first.
    background : BackgroundModel, optional
        See :func:`measure_frame` (:func:`coinvision.measure.background.choose_segmentation`
        decides whether a clip has one).

    Returns
    -------
    list of FrameMeasurement
        One per frame, in order; an unreadable frame is flagged ``unreadable`` (the reader has
        already warned, naming it) and the batch goes on.
    """
    out: list[FrameMeasurement] = []
    pending: list[tuple[FrameMeasurement, list[_Job]]] = []
    seen: list[tuple[int, Ellipse]] = []
    for fr in frames:
        k = int(fr.index)
        hint = _predict(seen, k) if track else None
        m, jobs, rim = _measure(fr.image, config, k, float(fr.t), hint,
                                getattr(fr, "bit_depth", None), background)
        if point_map is not None and jobs:
            m, jobs = _in_ideal_image(m, jobs, point_map)
        if fr.image is None:
            err = getattr(fr, "error", None)
            src = getattr(fr, "source", f"frame {fr.index}")
            m = FrameMeasurement(m.frame, m.t, flags=m.flags,
                                 reason=f"{src}: {err}" if err else m.reason)
        elif rim is not None:
            seen = [*seen[-1:], (k, rim)]
        logger.debug("frame %d: flags %s %s", m.frame, sorted(m.flags), m.reason)
        pending.append((m, jobs))
        if len(pending) >= _REFINE_CHUNK:
            out.extend(_apply_refinements(pending))
            pending = []
    out.extend(_apply_refinements(pending))
    return out


#: Frames whose fits are refined together by :func:`measure_frames`.
_REFINE_CHUNK = 128
