"""Ellipses in the image: the result types and the fits (``docs/conventions.md`` §1, §6).

Convention (``docs/conventions.md`` §1): pixel coordinates (u, v), u right, v down, origin
at the top-left pixel's centre; centre (cx, cy) in px; semi-axes a ≥ b > 0 in px; angle
θ ∈ [0, π) of the major axis, measured from +u toward +v (clockwise on screen). Every
constructor path goes through :func:`_normalised`, which swaps the axes when b > a and wraps
θ into [0, π).

This module is the public face: import the types and the fits from here. The work is split by
concept: :mod:`~coinvision.geometry.ellipse_model` (the types, conics → parameters),
:mod:`~coinvision.geometry.ellipse_distance` (foot points, orthogonal and Sampson residuals,
covariance), :mod:`~coinvision.geometry.ellipse_algebraic` (the direct and AMS fits in
normalised coordinates) and :mod:`~coinvision.geometry.ellipse_refine` (the
Levenberg–Marquardt refinement); many fits at once: :mod:`~coinvision.geometry.ellipse_batch`.

Fits
----
- :func:`fit_ellipse_direct`: Fitzgibbon, Pilu & Fisher's ellipse-specific direct least squares
  in the numerically stable form of Halir & Flusser (1998), on centred and scaled coordinates;
  its rms and covariance from first-order (Sampson) distances unless ``exact=True``.
- :func:`fit_ellipse`: the direct fit refined by Levenberg–Marquardt on the exact orthogonal
  (geometric) distances over (cx, cy, a, b, θ) — the maximum-likelihood estimate under isotropic
  Gaussian noise, which removes the direct fit's bias on short arcs and thin ellipses.
- :func:`fit_ellipse_cv2`: OpenCV's direct (the same Fitzgibbon estimator, in C) or AMS fit,
  normalised at the boundary, with the same first-order rms and covariance — the fast path
  for fits that need no refinement.
- :func:`fit_ellipse_ml`: a slow, independent reference for the same maximum-likelihood
  estimate (scipy.optimize.least_squares), used by the tests and the benchmark as "the limit".

Every fit returns an :class:`EllipseFit` or a falsy :class:`FitFailure` carrying its reason;
no NaN ever leaves a fit.
"""

from __future__ import annotations

import logging
import math
from typing import Literal

import numpy as np

from coinvision.geometry.ellipse_algebraic import (  # noqa: F401  (re-exported)
    _DESIGN_I,
    _DESIGN_J,
    _ams_normalised,
    _cov_scale,
    _denormalise,
    _direct_normalised,
    _direct_start,
    _finish,
    _largest_real_eigenpair,
    _prepare,
    _Prepared,
    _scale_inf_cov,
    _sym3_eigvals,
)
from coinvision.geometry.ellipse_distance import (  # noqa: F401  (re-exported)
    _covariance,
    _feet,
    _foot,
    _foot_local,
    _local,
    _sampson_gram,
    _sampson_residuals_jacobian,
)
from coinvision.geometry.ellipse_model import (  # noqa: F401  (re-exported)
    _AMS_MAX_AXIS,
    _EPS,
    _HALF_PI,
    _TWO_PI,
    DEFAULT_CONFIG,
    Ellipse,
    EllipseFit,
    EllipseFitConfig,
    FitFailure,
    _as_points,
    _conic_to_params,
    _conic_to_params_floats,
    _normalised,
)
from coinvision.geometry.ellipse_refine import (  # noqa: F401  (re-exported)
    _evaluate,
    _odr,
    _refine,
)

log = logging.getLogger(__name__)


# ================================================================================== public fits
def fit_ellipse_direct(points: np.ndarray, *, config: EllipseFitConfig | None = None,
                       exact: bool = False) -> EllipseFit | FitFailure:
    """Fitzgibbon's ellipse-specific direct least-squares fit (Halir–Flusser form).

    The points are centred on their mean and scaled to unit RMS radius before the fit, and
    the parameters scaled back, so centres far from the origin lose no precision.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Edge points (u, v), px (docs/conventions.md §1).
    config : EllipseFitConfig, optional
        Guards' thresholds.
    exact : bool
        Compute `rms` and `cov` from the exact orthogonal distances (foot points) at the
        direct solution. Default: from their first-order (Sampson) approximation F/‖∇F‖,
        about 10× cheaper, equal to first order in distance / curvature radius (it departs
        from the exact value where the curvature radius b²/a is not large against the
        residuals: thin, near edge-on ellipses).

    Returns
    -------
    EllipseFit or FitFailure
        ``method="direct"`` (docs/conventions.md §1: a ≥ b, θ ∈ [0, π) from +u toward +v).
    """
    cfg = config or DEFAULT_CONFIG
    started = _direct_start(points, cfg)
    if isinstance(started, FitFailure):
        return started
    pr, p0 = started
    return _finish(p0, pr, cfg, "direct", exact=exact)


def fit_ellipse_cv2(points: np.ndarray, *, method: Literal["direct", "ams"] = "direct",
                    config: EllipseFitConfig | None = None) -> EllipseFit | FitFailure:
    """OpenCV's algebraic fit (C, ~10 µs) with this module's first-order rms and covariance.

    ``"direct"``: ``cv2.fitEllipseDirect`` — the same estimator as :func:`fit_ellipse_direct`
    (Fitzgibbon), equal to it up to OpenCV's float32 arithmetic (~1e-6 px on points centred
    on their mean first); ``"ams"``: ``cv2.fitEllipseAMS`` (Taubin-like, nearer maximum
    likelihood, docs/conventions.md §6). OpenCV's box is normalised at the boundary
    (:meth:`Ellipse.from_cv2_box`, docs/conventions.md §1). `rms` and `cov` come from the
    first-order (Sampson) distances at that ellipse, as for :func:`fit_ellipse_direct`. Where OpenCV
    fails, returns no proper ellipse, or the covariance is undefined, the result is
    :func:`fit_ellipse_direct`'s (its guards name the reason); so also for collinear points
    (2×2 scatter). Fewer than five distinct points in general position (JᵀJ singular) are a
    :class:`FitFailure`.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Edge points (u, v), px (docs/conventions.md §1).
    method : {"direct", "ams"}
    config : EllipseFitConfig, optional
        Guards' thresholds.

    Returns
    -------
    EllipseFit or FitFailure
        ``method`` is ``"direct"`` or ``"ams"`` (docs/conventions.md §1: a ≥ b, θ ∈ [0, π)
        from +u toward +v).
    """
    import cv2

    cfg = config or DEFAULT_CONFIG
    if method not in ("direct", "ams"):
        raise ValueError(f"unknown method {method!r} (expected 'direct' or 'ams')")
    pts = np.asarray(points, dtype=float) if not isinstance(points, np.ndarray) else points
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < cfg.min_points:
        return fit_ellipse_direct(points, config=cfg)
    n = pts.shape[0]
    mu = pts.sum(axis=0) * (1.0 / n)
    q = pts - mu
    qt = np.ascontiguousarray(q.T)
    sxx, syy, sxy = float(qt[0] @ qt[0]), float(qt[1] @ qt[1]), float(qt[0] @ qt[1])
    if not (sxx * syy - sxy * sxy > cfg.degenerate_rtol * (sxx + syy) ** 2):
        return fit_ellipse_direct(points, config=cfg)        # collinear, NaN: its reason
    fitter = cv2.fitEllipseDirect if method == "direct" else cv2.fitEllipseAMS
    try:
        (cx, cy), (w, h), ang = fitter(q.astype(np.float32))
    except cv2.error:
        return fit_ellipse_direct(points, config=cfg)
    lo, hi = q.min(axis=0).tolist(), q.max(axis=0).tolist()
    span = math.hypot(hi[0] - lo[0], hi[1] - lo[1])
    if not (w > 0.0 and h > 0.0 and math.isfinite(w + h + cx + cy + ang + span)
            and 0.5 * max(w, h) <= cfg.max_axis_span * span):
        return fit_ellipse_direct(points, config=cfg)
    th = math.radians(ang)
    if h > w:
        w, h, th = h, w, th + _HALF_PI
    pc = [float(cx), float(cy), 0.5 * float(w), 0.5 * float(h), th % math.pi]
    G = _sampson_gram(qt, pc)
    ssr = float(G[5, 5])
    H = G[:5, :5]
    if not (math.isfinite(ssr) and np.isfinite(H).all()):
        return fit_ellipse_direct(points, config=cfg)
    # fewer than five distinct points in general position: a family of conics fits them and
    # JᵀJ is singular (over (cx, cy, a, b) where θ is undetermined, an exact circle)
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    Hs = H / np.outer(d, d)
    if H[4, 4] <= 1e-14 * max(H[0, 0], H[1, 1], H[2, 2], H[3, 3], 1e-300):
        Hs = Hs[:4, :4]
    if np.linalg.eigvalsh(Hs)[0] <= cfg.degenerate_rtol:
        return FitFailure("degenerate points (fewer than 5 distinct points in general position:"
                          " JᵀJ singular)")
    cov = _covariance(None, ssr, n, H=H)
    if cov is None:
        return fit_ellipse_direct(points, config=cfg)
    ell = Ellipse(pc[0] + float(mu[0]), pc[1] + float(mu[1]), pc[2], pc[3], pc[4])
    return EllipseFit(ellipse=ell, rms=math.sqrt(max(ssr, 0.0) / n), cov=cov, n_points=n,
                      method=method)


def fit_ellipse(points: np.ndarray, *, method: Literal["refined", "direct"] = "refined",
                config: EllipseFitConfig | None = None) -> EllipseFit | FitFailure:
    """Fit an ellipse to edge points: the direct fit, refined geometrically.

    The refinement is Levenberg–Marquardt (Gauss–Newton while it descends) on the exact
    orthogonal distances over (cx, cy, a, b, θ), started from the direct fit, with the foot
    points iterated along with the parameters: the maximum-likelihood fit for isotropic
    Gaussian edge noise, free of the direct fit's bias on short arcs and thin ellipses.
    `rms` and `cov` come from the exact distances at the optimum.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Edge points (u, v), px (docs/conventions.md §1).
    method : {"refined", "direct"}
        ``"direct"`` returns :func:`fit_ellipse_direct` (first-order `rms` and `cov`).
    config : EllipseFitConfig, optional
        Iteration limits and guards.

    Returns
    -------
    EllipseFit or FitFailure
        Ellipse in the convention of docs/conventions.md §1 (a ≥ b, θ ∈ [0, π) from +u
        toward +v). ``method`` is ``"refined"``, or ``"direct-fallback"`` if the refinement
        failed (logged).
    """
    cfg = config or DEFAULT_CONFIG
    if method == "direct":
        return fit_ellipse_direct(points, config=cfg)
    if method != "refined":
        raise ValueError(f"unknown method {method!r} (expected 'refined' or 'direct')")
    started = _direct_start(points, cfg)
    if isinstance(started, FitFailure):
        return started
    pr, p0 = started
    start = _ams_normalised(pr) if cfg.ams_start else None
    out = _refine(pr.xy, p0 if start is None else start, cfg)
    if isinstance(out, str):
        log.debug("ellipse refinement failed (%s); falling back to the direct fit", out)
        return _finish(p0, pr, cfg, "direct-fallback", exact=False)
    p, ssr, H = out
    if p[3] > p[2]:                    # the same ellipse with a ≥ b: swap the a, b rows
        perm = [0, 1, 3, 2, 4]
        H = H[np.ix_(perm, perm)]
        p = np.array([p[0], p[1], p[3], p[2], p[4] + 0.5 * math.pi])
    fit = _finish(p, pr, cfg, "refined", ssr=ssr, H=H)
    if not fit:
        log.debug("refined ellipse rejected (%s); falling back to the direct fit", fit.reason)
        return _finish(p0, pr, cfg, "direct-fallback", exact=False)
    return fit


def fit_ellipse_ml(points: np.ndarray, *, formulation: Literal["nested", "full"] = "nested",
                   start: Ellipse | None = None, n_samples: int = 64,
                   config: EllipseFitConfig | None = None) -> EllipseFit | FitFailure:
    """Reference maximum-likelihood (orthogonal-distance) fit; slow, for tests and benchmarks.

    Independent of :func:`fit_ellipse`'s machinery: scipy.optimize.least_squares with
    finite-difference Jacobians, and foot points found by dense sampling of the parametric
    angle followed by Newton's method on the orthogonality condition.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Edge points (u, v), px.
    formulation : {"nested", "full"}
        ``"nested"``: minimise Σ dᵢ² over (cx, cy, a, b, θ), each dᵢ from its own foot-point
        solve. ``"full"``: Gander–Golub–Strebel, minimise Σ‖xᵢ − X(φᵢ)‖² jointly over the five
        parameters and the n parametric angles φᵢ (sparse Jacobian).
    start : Ellipse, optional
        Starting ellipse (default: the direct fit).
    n_samples : int
        Parametric angles sampled to start each foot-point solve.

    Returns
    -------
    EllipseFit or FitFailure
        ``method="ml"``; `rms` and `cov` as for the other fits.
    """
    from scipy.optimize import least_squares

    # Longer than most (about 100 lines with its docstring) on purpose: the reference fit is
    # kept in one piece, independent of the refinement it checks, so it can be read as such.
    cfg = config or DEFAULT_CONFIG
    pr = _prepare(points, cfg)
    if isinstance(pr, FitFailure):
        return pr
    if start is None:
        pn = _direct_normalised(pr, cfg)
        if isinstance(pn, FitFailure):
            return pn
        p0 = np.array(pn)
    else:
        p0 = np.array([(start.cx - pr.mu[0]) / pr.scale, (start.cy - pr.mu[1]) / pr.scale,
                       start.a / pr.scale, start.b / pr.scale, start.theta])
    x, y = pr.x, pr.y
    grid = np.linspace(0.0, _TWO_PI, n_samples, endpoint=False)

    def feet_phi(p: np.ndarray) -> np.ndarray:
        cx, cy, a, b, th = p
        c, s = math.cos(th), math.sin(th)
        xl = c * (x - cx) + s * (y - cy)
        yl = -s * (x - cx) + c * (y - cy)
        d2 = (xl[:, None] - a * np.cos(grid)) ** 2 + (yl[:, None] - b * np.sin(grid)) ** 2
        phi = grid[np.argmin(d2, axis=1)]
        for _ in range(30):  # Newton on g(φ) = (a² − b²) sin φ cos φ − a x sin φ + b y cos φ
            sp, cp = np.sin(phi), np.cos(phi)
            g = (a * a - b * b) * sp * cp - a * xl * sp + b * yl * cp
            dg = (a * a - b * b) * (cp * cp - sp * sp) - a * xl * cp - b * yl * sp
            step = np.where(np.abs(dg) > 0, g / np.where(dg == 0, 1.0, dg), 0.0)
            step = np.clip(step, -0.5 * _TWO_PI / n_samples, 0.5 * _TWO_PI / n_samples)
            phi = phi - step
            if np.max(np.abs(step)) < 1e-13:
                break
        return phi

    def nested(p: np.ndarray) -> np.ndarray:
        cx, cy, a, b, th = p
        phi = feet_phi(p)
        c, s = math.cos(th), math.sin(th)
        ex, ey = a * np.cos(phi), b * np.sin(phi)
        return np.hypot(x - (cx + c * ex - s * ey), y - (cy + s * ex + c * ey))

    n = x.size
    try:
        if formulation == "nested":
            res = least_squares(nested, p0, method="lm", diff_step=1e-7, xtol=1e-14,
                                ftol=1e-14, gtol=1e-14, max_nfev=2000)
            p = res.x
        elif formulation == "full":
            from scipy.sparse import lil_matrix

            def full(z: np.ndarray) -> np.ndarray:
                cx, cy, a, b, th = z[:5]
                phi = z[5:]
                c, s = math.cos(th), math.sin(th)
                ex, ey = a * np.cos(phi), b * np.sin(phi)
                return np.concatenate((x - (cx + c * ex - s * ey), y - (cy + s * ex + c * ey)))

            sparsity = lil_matrix((2 * n, 5 + n), dtype=int)
            sparsity[:, :5] = 1
            idx = np.arange(n)
            sparsity[idx, 5 + idx] = 1
            sparsity[n + idx, 5 + idx] = 1
            z0 = np.concatenate((p0, feet_phi(p0)))
            res = least_squares(full, z0, method="trf", jac_sparsity=sparsity, x_scale="jac",
                                xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=500)
            p = res.x[:5]
        else:
            raise ValueError(f"unknown formulation {formulation!r}")
    except (ValueError, np.linalg.LinAlgError) as exc:
        if "formulation" in str(exc):
            raise
        return FitFailure(f"ML fit failed: {exc}")
    if not res.success or not np.all(np.isfinite(p)) or not (p[2] > 0 and p[3] > 0):
        return FitFailure(f"ML fit did not converge: {res.message}")
    pn = np.array(_normalised(*p))
    return _finish(pn, pr, cfg, "ml")
