"""The rim: the outline's sub-pixel edge points, the algebraic fits, the thick coin's
mid-plane ellipse, the residual tests.

Ellipses follow docs/conventions.md §1: (u, v) px, origin at the top-left pixel's centre,
a ≥ b, θ ∈ [0, π) from +u toward +v.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.jit import kernel
from coinvision.measure import _fit
from coinvision.measure.config import MeasureConfig
from coinvision.measure.subpixel import (
    _rim_band_fit,
    edge_pass,
    ellipse_normals,
    ellipse_residuals,
    model_image,
    model_shifts,
    silhouette_coverage,
)


def _first_ellipse(pts: np.ndarray, method: str = "direct") -> Ellipse | None:
    """OpenCV's direct (or AMS) fit of ≥ 6 points (u, v), px, or None where it finds none."""
    if len(pts) < 6:
        return None
    fitter = cv2.fitEllipseDirect if method == "direct" else cv2.fitEllipseAMS
    try:
        return _fit.cv2_box_to_ellipse(fitter(pts.astype(np.float32, copy=False)))
    except cv2.error:
        return None

def _residual_check_ellipse(e: Ellipse, pts: np.ndarray, cfg: MeasureConfig, what: str,
                            r: np.ndarray | None = None) -> str:
    """:func:`_residual_check` for a bare ellipse: the RMS from the same first-order
    distances (``r``: those of ``pts`` from ``e``, if already computed)."""
    if r is None:
        r = ellipse_residuals(e, pts)
    rms = math.sqrt(float(r @ r) / max(len(r), 1))
    if rms > cfg.max_rms_px:
        return f"{what} rms {rms:.2f} px > {cfg.max_rms_px}"
    worst = float(np.max(np.abs(r)))
    if worst > cfg.max_residual_px:
        return f"{what} largest residual {worst:.2f} px > {cfg.max_residual_px}"
    return ""

#: Outline points farther than this many robust σ from the ellipse are outliers
#: (:func:`_inliers`).
_OUTLIER_Z = 3.0


def _inliers(e: Ellipse, pts: np.ndarray, cfg: MeasureConfig
             ) -> tuple[np.ndarray, np.ndarray]:
    """Which points lie within ``_OUTLIER_Z`` robust σ (1.4826·MAD, at least
    ``max_rms_px``) of ``e``, and the points' residuals (:func:`ellipse_residuals`)."""
    r = ellipse_residuals(e, pts)
    a = np.abs(r)
    if not len(r) or float(a.max()) <= cfg.max_rms_px:
        return np.ones(len(r), dtype=bool), r      # the bound is at least max_rms_px
    sig = 1.4826 * _median(np.abs(r - _median(r)))
    return a <= max(_OUTLIER_Z * sig, cfg.max_rms_px), r

def _median(x: np.ndarray) -> float:
    """``numpy.median`` of a 1-D float array, to the bit, without its wrapper's cost."""
    n = x.size
    h = n // 2
    if n % 2:
        return float(np.partition(x, h)[h])
    p = np.partition(x, (h - 1, h))
    return float((p[h - 1] + p[h]) / p.dtype.type(2))

def _refine(roi: np.ndarray, pts: np.ndarray, inside: float, outside: float | None,
            cfg: MeasureConfig) -> np.ndarray | None:
    """Sub-pixel edge points (ROI coordinates) from pixel contour points, or None."""
    e0 = _first_ellipse(pts)
    if e0 is None:
        return None
    refined, _ = edge_pass(roi, pts, ellipse_normals(e0, pts), inside, outside,
                           half_width=cfg.profile_half_width_px, step=cfg.profile_step_px,
                           min_contrast=cfg.min_contrast)
    return refined if len(refined) >= 0.5 * len(pts) else None

def _refine_local_inside(roi: np.ndarray, pts: np.ndarray, dark: float, cfg: MeasureConfig,
                         *, from_pixels: bool = False, model: bool = True
                         ) -> np.ndarray | None:
    """Second sub-pixel pass of the rim with the grey level just inside each edge point.

    Where the shaded rim band of a thick coin forms the silhouette's edge, the inside of the
    edge is the band's grey (up to ~110), not the face's black: the half level between black
    and the background then lies inside the true edge and shrinks the ellipse on that side.
    The inside level is sampled ``rim_inside_offset_px`` inside each first-pass point; where
    it exceeds black by more than ``rim_band_min_step`` of the edge's contrast it replaces
    black, and the crossing is found again. With ``from_pixels`` the points are the pixel
    outline's (which sits ≈ ½ px inside the edge, docs/conventions.md §6) and this is the only pass:
    the
    inside level is sampled ½ px less deep, the same distance from the edge. Then, with
    ``model`` and ``from_pixels``, the edge measurement's own bias is taken out
    (:func:`_rim_edge_model`, ``edge_model_passes`` times) on silhouettes smaller than
    ``edge_model_rim_max_px``.
    """
    e1 = _first_ellipse(pts)
    if e1 is None:
        return None
    refined, _ = edge_pass(
        roi, pts, ellipse_normals(e1, pts), None, None, half_width=cfg.profile_half_width_px,
        step=cfg.profile_step_px, min_contrast=cfg.min_contrast,
        inside_offset=cfg.rim_inside_offset_px - (0.5 if from_pixels else 0.0), dark=dark,
        band_min_step=cfg.rim_band_min_step)
    if len(refined) < 0.5 * len(pts):
        return None
    if model and from_pixels and cfg.edge_model_rim and e1.a < cfg.edge_model_rim_max_px:
        base = refined
        for _ in range(cfg.edge_model_passes):
            moved = _rim_edge_model(roi, base, refined, dark, cfg)
            if moved is None:
                break
            refined = moved
    return refined


def _rim_edge_model(roi: np.ndarray, base: np.ndarray, current: np.ndarray, dark: float,
                    cfg: MeasureConfig) -> np.ndarray | None:
    """The silhouette's sub-pixel edge points ``base`` with the edge measurement's own bias
    taken out, the model's ellipses fitted to ``current`` (``base`` or a previous pass's).

    The model is the thick coin's silhouette as :func:`midplane_points` has it (the
    mid-plane ellipse swept ±L/2 along its minor axis), dark on the ROI's median outside
    level, as an ideal sensor takes it (:func:`silhouette_coverage`); its pixel outline (at
    the half level) and its sub-pixel points are found as the frame's are
    (:func:`_refine_local_inside`), and each model point's signed distance from the model
    (after :func:`midplane_points`, the distance the mid-plane fit minimises) is its error.
    Each of ``base`` is moved back along the silhouette's normal by the error of the
    nearest model point (none within 1 px: no move). With
    ``MeasureConfig.edge_model_rim_band`` the silhouette beside the face seen (the lit rim
    band) takes the level the image has there (:func:`rim_band`), not the face's.
    Near edge-on (no mid-plane fitted) and where the model's edge is not found: None. The
    model's outline is the half-level one:
    the measure stage does not use it on an outline found below a capped threshold or grown
    over the rim band (:func:`coinvision.measure.frame._measure`), whose pixels the model's
    do not match.
    """
    e = _first_ellipse(current)
    if e is None or e.axis_ratio < cfg.edge_on_ratio:
        return None
    k2 = 0.5 * cfg.coin_thickness_ratio
    mid = _midplane_ellipse(current, e, cfg) if k2 > 0 else e
    if mid is None or not mid.b > 0.5:
        return None
    c = mid.axis_ratio
    half = k2 * mid.a * math.sqrt(max(1.0 - c * c, 0.0))
    cov = silhouette_coverage(mid, half, roi.shape)
    bg = roi[cov == 0.0]
    if bg.size < 10:
        return None
    out = float(_median(bg.astype(np.float64)))
    if abs(out - dark) < cfg.min_contrast:
        return None
    band = rim_band(roi, mid, half, cov, dark, out) if cfg.edge_model_rim_band else None
    sim = model_image(cov, dark, out, band=band)
    level = 0.5 * (out + dark)
    pix = largest_outline((sim < level if out > dark else sim > level).view(np.uint8))
    if pix is None:
        return None
    model = _refine_local_inside(sim, pix, dark, cfg, from_pixels=True, model=False)
    if model is None:
        return None
    err = mid.signed_distance(midplane_points(model, mid, k2) if k2 > 0 else model)
    return moved_by_model(base, model, err, e)


def rim_band(roi: np.ndarray, mid: Ellipse, half: float, coverage: np.ndarray,
             dark: float, outside: float, *, min_pixels: int = 8, grow_px: float = 0.25,
             shifts: tuple[float, ...] = tuple(0.1 * k for k in range(-2, 9))
             ) -> tuple[np.ndarray, np.ndarray] | None:
    """The lit rim band of a thick coin's silhouette, read from the image: (the face's pixel
    coverage, the band's level per pixel) for
    :func:`~coinvision.measure.subpixel.model_image`'s ``band``, or None where the band is
    too narrow to read (fewer than ``min_pixels`` pixels at least a quarter band).

    The silhouette (``coverage``: the mid-plane ellipse ``mid`` swept ±``half`` px along its
    minor axis m̂) is the face seen — ``mid`` moved by s·``half``·m̂, s = ±1 — and beside it
    the cylindrical rim, a crescent up to 2·``half`` px wide. Its grey follows the light's
    angle to the rim's normal, modelled as B(φ) = b₀ + b₁ cos φ + b₂ sin φ in the ellipse's
    parametric angle φ. ``mid`` is fitted to the biased edge (the bias this band makes: the
    edge sits inside the outline on the band's side), so the band's outer edge is let move
    out by δ (``shifts``, px; linearised, the coverage's change for ``grow_px``): for each s
    and δ a pixel is, in the model, outside·(1 − c_δ) + B·(c_δ − c_s) + dark·c_s (c_s the
    face's coverage); B is fitted by least squares and the (s, δ) with the smallest squared
    residual over the pixels either hypothesis' band touches is taken. B is clipped to
    [min(dark, outside), the brightest pixel there]. The model image keeps ``mid``'s
    geometry (it must reproduce the measurement's own error there); only B is read."""
    mu, mv = -math.sin(mid.theta), math.cos(mid.theta)

    def moved(d: float, grow: float) -> Ellipse:   # centre moved d along m̂, b grown
        return Ellipse(mid.cx + d * mu, mid.cy + d * mv, mid.a, mid.b + grow, mid.theta)

    # the faces s = ±1; the band of face s is on the side −s·m̂: that side's edges (the
    # outline's and the face's) moved out by grow_px (the centre by half that toward it, b
    # grown by half)
    g2 = 0.5 * grow_px
    regions = [(moved(sg * half, 0.0), 0.0) for sg in (1.0, -1.0)]
    regions += [(moved(-sg * g2, g2), half) for sg in (1.0, -1.0)]
    regions += [(moved(sg * (half - g2), g2), 0.0) for sg in (1.0, -1.0)]
    regions.append((mid, half))      # the silhouette itself (its pixels' box)
    ells = np.array([(e.cx, e.cy, e.a, max(float(e.b), 1e-6), e.theta, max(float(hf), 0.0))
                     for e, hf in regions])
    frame = np.array([mid.cx, mid.cy, mid.a, max(mid.b, 1e-6), math.cos(mid.theta),
                      math.sin(mid.theta)])
    faces = np.empty((2, *coverage.shape))
    level = np.empty(coverage.shape)
    coef = np.empty(3)
    k = _rim_band_fit(np.ascontiguousarray(roi, dtype=np.float64),
                      np.ascontiguousarray(coverage, dtype=np.float64), ells, frame,
                      float(dark), float(outside), float(grow_px),
                      np.asarray(shifts, dtype=np.float64), int(min_pixels), faces, level, coef)
    return None if k < 0 else (faces[k], level)


def largest_outline(mask: np.ndarray) -> np.ndarray | None:
    """The pixel outline (n, 2) float64, ROI px) of ``mask``'s largest external component
    (non-zero pixels; an edge model's image thresholded), or None where it has under 6
    points."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    return c[:, 0, :].astype(np.float64) if len(c) >= 6 else None


def moved_by_model(points: np.ndarray, model: np.ndarray, errors: np.ndarray,
                   ellipse: Ellipse) -> np.ndarray:
    """``points`` moved back along ``ellipse``'s normals by the error (px) of each one's
    nearest edge-model point (:func:`~coinvision.measure.subpixel.model_shifts`)."""
    return points - model_shifts(points, model, errors)[:, None] * ellipse_normals(ellipse,
                                                                                  points)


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
    pts = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty_like(pts)
    _unthicken_by(pts, ellipse, half_thickness_ratio, out)
    return out


def _unthicken_by(points: np.ndarray, ellipse: Ellipse, half_thickness_ratio: float,
                  out: np.ndarray) -> None:
    """:func:`midplane_points` of float64 ``points`` into ``out`` (float64)."""
    c = ellipse.axis_ratio
    half = half_thickness_ratio * ellipse.a * math.sqrt(max(1.0 - c * c, 0.0))
    _unthicken(points, float(ellipse.cx), float(ellipse.cy), -math.sin(ellipse.theta),
               math.cos(ellipse.theta), half, out)


@kernel
def _unthicken(points: np.ndarray, cx: float, cy: float, mu: float, mv: float, half: float,
               out: np.ndarray) -> None:
    """out = points − clip((points − c)·m̂, −half, half)·m̂ (see :func:`midplane_points`)."""
    for i in range(points.shape[0]):
        t = (points[i, 0] - cx) * mu + (points[i, 1] - cy) * mv
        t = min(max(t, -half), half)
        out[i, 0] = points[i, 0] - t * mu
        out[i, 1] = points[i, 1] - t * mv


def _midplane_ellipse(pts: np.ndarray, start: Ellipse, cfg: MeasureConfig) -> Ellipse | None:
    """The mid-plane ellipse by fixed-point iteration of direct fits (ROI coordinates).

    Each step un-thickens the outline with the last estimate (:func:`midplane_points`) and
    fits it directly (:func:`_first_ellipse`); the map contracts by ≈ h/ρ per step. Stops
    when no parameter moves by more than ``midplane_tol_px`` (θ counted as a·Δθ, px), or after
    ``midplane_iterations`` steps.
    """
    k2 = 0.5 * cfg.coin_thickness_ratio
    # start: the silhouette's minor axis is the mid-plane's plus the half-length L/2 of the
    # thickness segment (the major axis is the same), L/2 taken at the silhouette's b/a
    c = start.axis_ratio
    half = k2 * start.a * math.sqrt(max(1.0 - c * c, 0.0))
    e = Ellipse(start.cx, start.cy, start.a, max(start.b - half, 0.5 * start.b), start.theta)
    p64 = np.ascontiguousarray(pts, dtype=np.float64)
    flat = np.empty_like(p64)          # the un-thickened outline
    for _ in range(cfg.midplane_iterations):
        _unthicken_by(p64, e, k2, flat)
        e1 = _first_ellipse(flat)
        if e1 is None or not e1.b > 0:
            return None
        d_th = abs(math.remainder(e1.theta - e.theta, math.pi)) * e1.a
        moved = max(abs(e1.cx - e.cx), abs(e1.cy - e.cy), abs(e1.a - e.a), abs(e1.b - e.b), d_th)
        e = e1
        if moved < cfg.midplane_tol_px:
            break
    return e
