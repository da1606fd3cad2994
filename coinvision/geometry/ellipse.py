"""Ellipses in the image: the result types and the fits (GUIDE §1, §6).

Convention (GUIDE §1): pixel coordinates (u, v), u right, v down, origin at the top-left
pixel's centre; centre (cx, cy) in px; semi-axes a ≥ b > 0 in px; angle θ ∈ [0, π) of the
major axis, measured from +u toward +v (clockwise on screen). Every constructor path goes
through :func:`_normalised`, which swaps the axes when b > a and wraps θ into [0, π).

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
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

log = logging.getLogger(__name__)

_TWO_PI = 2.0 * math.pi
_AMS_MAX_AXIS = 1e3     # normalised units (the points' RMS radius is 1): larger is no start
_HALF_PI = 0.5 * math.pi
_FOOT_TOL = 1e-8       # rad: a foot angle's last Newton step below this leaves it exact
_FOOT_TOL_FAST = 1e-6  # rad: the same for the all-points Newton path (error ≈ K·step², see
#                        _feet_newton)


def _normalised(cx: float, cy: float, a: float, b: float,
                theta: float) -> tuple[float, float, float, float, float]:
    """The one place where ellipse parameters are put into GUIDE §1's convention.

    Swaps the axes (θ += π/2) when b > a and wraps θ into [0, π).

    Raises
    ------
    ValueError
        If a parameter is not finite, an axis is negative, or both axes are zero.
    """
    cx, cy, a, b, theta = float(cx), float(cy), float(a), float(b), float(theta)
    isfinite = math.isfinite
    if not (isfinite(cx) and isfinite(cy) and isfinite(a) and isfinite(b) and isfinite(theta)):
        raise ValueError(f"non-finite ellipse parameter: {(cx, cy, a, b, theta)!r}")
    if a < 0.0 or b < 0.0:
        raise ValueError(f"negative semi-axis: a={a!r}, b={b!r}")
    if b > a:
        a, b = b, a
        theta += 0.5 * math.pi
    if a == 0.0:
        raise ValueError("both semi-axes are zero")
    theta = math.fmod(theta, math.pi)
    if theta < 0.0:
        theta += math.pi
    if theta >= math.pi:  # rounding of the wrap
        theta = 0.0
    return cx, cy, a, b, theta


@dataclass(frozen=True)
class Ellipse:
    """An ellipse in image coordinates (GUIDE §1).

    Construction normalises: axes are swapped if b > a and θ is wrapped into [0, π), so
    ``Ellipse(0, 0, 1, 2, 0)`` is the ellipse with a = 2, b = 1, θ = π/2.

    Parameters
    ----------
    cx, cy : float
        Centre, px.
    a, b : float
        Semi-major and semi-minor axes, px, a ≥ b > 0 (b = 0, a segment, is accepted for
        truth values such as an exactly edge-on disk; fits never return it).
    theta : float
        Angle of the major axis in [0, π), rad, from +u toward +v.
    """

    cx: float
    cy: float
    a: float
    b: float
    theta: float

    def __post_init__(self) -> None:
        cx, cy, a, b, theta = _normalised(self.cx, self.cy, self.a, self.b, self.theta)
        self.__dict__.update(cx=cx, cy=cy, a=a, b=b, theta=theta)   # frozen: not setattr

    # ----------------------------------------------------------------------------- properties
    @property
    def axis_ratio(self) -> float:
        """b/a (1 for a circle, → 0 edge-on)."""
        return self.b / self.a

    @property
    def area(self) -> float:
        """Area π·a·b, px²."""
        return math.pi * self.a * self.b

    @property
    def params(self) -> np.ndarray:
        """(cx, cy, a, b, theta) as an array (px, px, px, px, rad)."""
        return np.array([self.cx, self.cy, self.a, self.b, self.theta])

    # ---------------------------------------------------------------------------------- conic
    def to_conic(self) -> np.ndarray:
        """Conic coefficients (A, B, C, D, E, F) of A u² + B uv + C v² + D u + E v + F = 0.

        Normalised to unit Euclidean norm, with the sign chosen so that A + C > 0: the conic
        is then negative inside the ellipse and positive outside.
        """
        c, s = math.cos(self.theta), math.sin(self.theta)
        a2, b2 = self.a * self.a, self.b * self.b
        A = a2 * s * s + b2 * c * c
        B = 2.0 * (b2 - a2) * s * c
        C = a2 * c * c + b2 * s * s
        D = -2.0 * A * self.cx - B * self.cy
        E = -B * self.cx - 2.0 * C * self.cy
        F = A * self.cx ** 2 + B * self.cx * self.cy + C * self.cy ** 2 - a2 * b2
        coeffs = np.array([A, B, C, D, E, F])
        return coeffs / np.linalg.norm(coeffs)

    @classmethod
    def from_conic(cls, coeffs: np.ndarray, *, rtol: float = 1e-12) -> Ellipse:
        """The ellipse A u² + B uv + C v² + D u + E v + F = 0 (any scale or sign).

        Parameters
        ----------
        coeffs : array_like, shape (6,)
            (A, B, C, D, E, F).
        rtol : float
            Relative tolerance below which the discriminant B² − 4AC counts as zero (a
            parabola). The constant term at the centre counts as zero (a single point) below
            32 ε of its rounding scale.

        Returns
        -------
        Ellipse
            In GUIDE §1's convention.

        Raises
        ------
        ValueError
            Naming the reason: "not finite", "all zero", "hyperbola", "parabola",
            "imaginary ellipse" or "degenerate (a single point)".
        """
        params = _conic_to_params(np.asarray(coeffs, dtype=float), rtol=rtol)
        return cls(*params)

    # ------------------------------------------------------------------------------ OpenCV
    @classmethod
    def from_cv2_box(cls, box: tuple) -> Ellipse:
        """From OpenCV's RotatedRect ``((cx, cy), (width, height), angle_deg)``.

        OpenCV's ``width`` is the full axis along ``angle`` (degrees, from +u toward +v) and
        ``height`` the full axis perpendicular to it; either may be the larger.
        """
        (cx, cy), (w, h), angle = box
        return cls(cx, cy, 0.5 * float(w), 0.5 * float(h), math.radians(float(angle)))

    def to_cv2_box(self) -> tuple[tuple[float, float], tuple[float, float], float]:
        """OpenCV's RotatedRect ``((cx, cy), (2a, 2b), θ in degrees)`` (for ``cv2.ellipse``)."""
        return (self.cx, self.cy), (2.0 * self.a, 2.0 * self.b), math.degrees(self.theta)

    # ------------------------------------------------------------------------------ geometry
    def points(self, n: int = 100, *, t: np.ndarray | None = None) -> np.ndarray:
        """Boundary points (u, v), px, shape (n, 2).

        Parameters
        ----------
        n : int
            Number of points, evenly spaced in the parametric angle over [0, 2π), when `t` is
            not given.
        t : array_like, optional
            Parametric angles, rad: the point is centre + a·cos t·Â + b·sin t·B̂ with Â the
            major-axis direction (cos θ, sin θ) and B̂ = (−sin θ, cos θ) in (u, v).
        """
        if t is None:
            t = np.linspace(0.0, _TWO_PI, int(n), endpoint=False)
        t = np.asarray(t, dtype=float).ravel()
        c, s = math.cos(self.theta), math.sin(self.theta)
        x, y = self.a * np.cos(t), self.b * np.sin(t)
        return np.column_stack((self.cx + c * x - s * y, self.cy + s * x + c * y))

    def foot_points(self, points: np.ndarray) -> np.ndarray:
        """The nearest boundary point to each point (exact orthogonal projection), shape (n, 2)."""
        pts = _as_points(points)
        c, s = math.cos(self.theta), math.sin(self.theta)
        du, dv = pts[:, 0] - self.cx, pts[:, 1] - self.cy
        xl, yl = c * du + s * dv, -s * du + c * dv
        fx, fy = _foot_local(xl, yl, self.a, self.b)
        return np.column_stack((self.cx + c * fx - s * fy, self.cy + s * fx + c * fy))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Orthogonal distance of each point from the ellipse, px: > 0 outside, < 0 inside.

        Exact (nearest boundary point, found by a safeguarded Newton iteration), vectorised.
        """
        pts = _as_points(points)
        c, s = math.cos(self.theta), math.sin(self.theta)
        du, dv = pts[:, 0] - self.cx, pts[:, 1] - self.cy
        xl, yl = c * du + s * dv, -s * du + c * dv
        fx, fy = _foot_local(xl, yl, self.a, self.b)
        dist = np.hypot(xl - fx, yl - fy)
        inside = (xl / self.a) ** 2 + (yl / self.b) ** 2 < 1.0 if self.b > 0 else False
        return np.where(inside, -dist, dist)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned orthogonal distance of each point from the ellipse, px, shape (n,)."""
        return np.abs(self.signed_distance(points))


@dataclass(frozen=True)
class EllipseFit:
    """A successful ellipse fit: the ellipse, its residual and its uncertainty.

    Parameters
    ----------
    ellipse : Ellipse
        The fitted ellipse (GUIDE §1 convention).
    rms : float
        RMS orthogonal distance of the points from the ellipse, px (exact for ``"refined"``
        and ``"ml"``; for ``"direct"`` and ``"direct-fallback"`` its first-order (Sampson)
        approximation, unless ``fit_ellipse_direct(..., exact=True)``).
    cov : numpy.ndarray
        5×5 covariance of (cx, cy, a, b, theta), px² / px·rad / rad²: σ̂²·(JᵀJ)⁻¹ with J the
        Jacobian of the same orthogonal residuals and σ̂² = SSR/(n − 5). Where θ is not
        determined (an exact circle) its variance is ``inf`` and its covariances 0.
    n_points : int
        Number of points fitted.
    method : str
        Which fit produced it: ``"direct"``, ``"refined"``, ``"direct-fallback"`` (refinement
        failed, the direct fit is returned), ``"ams"`` (:func:`fit_ellipse_cv2`) or ``"ml"``.
    """

    ellipse: Ellipse
    rms: float
    cov: np.ndarray = field(repr=False)
    n_points: int
    method: str

    def __bool__(self) -> bool:
        return True

    @property
    def se_axis_ratio(self) -> float:
        """Standard error of b/a (delta method on the a, b block of `cov`)."""
        a, b = self.ellipse.a, self.ellipse.b
        grad = np.array([-b / (a * a), 1.0 / a])
        var = float(grad @ self.cov[2:4, 2:4] @ grad)
        return math.sqrt(max(var, 0.0))

    @property
    def se_theta(self) -> float:
        """Standard error of θ, rad (``inf`` for an exact circle)."""
        return math.sqrt(max(float(self.cov[4, 4]), 0.0))


@dataclass(frozen=True)
class FitFailure:
    """A failed fit: falsy, and carries its reason (e.g. ``"hyperbola"``, ``"too few points"``)."""

    reason: str

    def __bool__(self) -> bool:
        return False


@dataclass(frozen=True, kw_only=True)
class EllipseFitConfig:
    """Tuning of the ellipse fits (all keyword-only).

    Parameters
    ----------
    min_points : int
        Fewest points accepted (6: five for the conic, one for the residual variance).
    max_iter : int
        Most Levenberg–Marquardt iterations of the refinement.
    step_tol : float
        The refinement stops when a step is smaller than this many standard errors.
    rtol : float
        ... or when the relative decrease of the sum of squared distances is below this.
    lm_lambda : float
        Initial Levenberg–Marquardt damping (relative to diag JᵀJ); it falls tenfold with
        every accepted step (to 0, Gauss–Newton, below 1e-5) and grows tenfold (from at least
        1e-6) on a failed one. (0 — plain Gauss–Newton from the direct fit — can jump to
        another local minimum on thin ellipses.)
    max_joint_evaluations : int
        Evaluations of the refinement with the foot points iterated along (one Halley step
        each) before it goes on with every evaluation's feet solved exactly (warm-started).
        0 (default): exact feet from the start — as fast on this kind of machine, and it
        reaches the same local minimum as the reference more often on short, noisy arcs.
    predict_stop : bool
        Also stop when the steps still to come are predicted below `step_tol` from the
        observed (fast, ρ ≤ 0.3) linear rate — saves an evaluation, but stops early more
        often on short, noisy arcs; off by default.
    ams_start : bool
        Start the refinement from the AMS fit (``cv2.fitEllipseAMS``, near maximum
        likelihood; default) rather than the direct fit, which is biased near edge-on and on
        arcs (more iterations). The direct fit is still made: it guards the input (collinear,
        degenerate points) and is the fallback.
    max_axis_span : float
        Largest accepted semi-major axis, in units of the points' span (bounding-box diagonal).
    degenerate_rtol : float
        Relative eigenvalue below which the points are taken to be collinear or to have fewer
        than five distinct points in general position.
    """

    min_points: int = 6
    max_iter: int = 30
    step_tol: float = 1e-2
    rtol: float = 1e-14
    lm_lambda: float = 1e-3
    max_joint_evaluations: int = 0
    predict_stop: bool = False
    max_axis_span: float = 1e6
    degenerate_rtol: float = 1e-12
    ams_start: bool = True


DEFAULT_CONFIG = EllipseFitConfig()


# =========================================================================== numerics (private)
def _as_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        pts = pts.reshape(-1, 2)
    return pts


def _conic_to_params(coeffs: np.ndarray, *, rtol: float = 1e-12
                     ) -> tuple[float, float, float, float, float]:
    """(cx, cy, a, b, theta) of a conic; raises ValueError naming why it is not an ellipse."""
    if coeffs.shape != (6,):
        raise ValueError(f"need 6 conic coefficients, got shape {coeffs.shape}")
    return _conic_to_params_floats(*coeffs.tolist(), rtol=rtol)


_EPS = float(np.finfo(float).eps)


def _conic_to_params_floats(A: float, B: float, C: float, D: float, E: float, F: float, *,
                            rtol: float = 1e-12) -> tuple[float, float, float, float, float]:
    """:func:`_conic_to_params` on six Python floats."""
    if not all(map(math.isfinite, (A, B, C, D, E, F))):
        raise ValueError("conic coefficients not finite")
    quad = math.sqrt(A * A + B * B + C * C)
    if quad == 0.0:
        if D == 0.0 and E == 0.0:
            raise ValueError("conic coefficients all zero (degenerate)")
        raise ValueError("degenerate conic (a line, not an ellipse)")
    A, B, C, D, E, F = A / quad, B / quad, C / quad, D / quad, E / quad, F / quad
    det = A * C - 0.25 * B * B          # = −(B² − 4AC)/4
    if det < -rtol:
        raise ValueError("conic is a hyperbola (B² − 4AC > 0), not an ellipse")
    if det <= rtol:
        raise ValueError("conic is a parabola (B² − 4AC = 0), not an ellipse")
    if A + C < 0.0:
        A, B, C, D, E, F = -A, -B, -C, -D, -E, -F
    # centre: [[2A, B], [B, 2C]] (cx, cy) = (−D, −E)
    cx = (B * E - 2.0 * C * D) / (4.0 * det)
    cy = (B * D - 2.0 * A * E) / (4.0 * det)
    f0 = F + 0.5 * (D * cx + E * cy)    # value at the centre
    scale = max(abs(F), abs(0.5 * D * cx), abs(0.5 * E * cy), 1e-300)
    if abs(f0) <= 32.0 * _EPS * scale:
        raise ValueError("degenerate conic (a single point), not an ellipse")
    if f0 > 0.0:
        raise ValueError("conic is an imaginary ellipse (no real points)")
    # eigenvalues of [[A, B/2], [B/2, C]]: lam_big + lam_small = A + C, product det
    half_diff = math.hypot(0.5 * (A - C), 0.5 * B)
    lam_big = 0.5 * (A + C) + half_diff
    lam_small = det / lam_big
    a = math.sqrt(-f0 / lam_small)
    b = math.sqrt(-f0 / lam_big)
    theta = 0.5 * math.atan2(-B, C - A)
    return _normalised(cx, cy, a, b, theta)


def _foot_start(X: np.ndarray, Y: np.ndarray, a: float, b: float) -> np.ndarray:
    """Starting foot angles in [0, π/2] for points (X, Y) ≥ 0 on x²/a² + y²/b² = 1.

    The radial guess atan2(a Y, b X) (exact on the curve); near the major vertex (guess below
    0.8 rad, a > b) the foot on the osculating parabola x = a − y²/(2R), R = b²/a, instead:
    the largest root of y³ + p y − q = 0, p = 2R (X − a + R), q = 2R² Y (Cardano, or the
    trigonometric form for three real roots inside the evolute's cusp), φ = arcsin(y/b) —
    where the radial guess leaves Newton's basin on thin ellipses (curvature radius b²/a
    below the distance; used for b < 0.4 a, where it saves iterations). For b > a (inside an
    iteration) the on-axis solution near the cusp on the v axis, arcsin(b Y / (b² − a²)),
    caps the guess.
    """
    phi = np.arctan2(a * Y, b * X)
    e2 = (a - b) * (a + b)
    if b < 0.4 * a:
        idx = np.flatnonzero(phi < 0.8)
        if idx.size:
            R = b * b / a
            p = (X[idx] - (a - R)) * (2.0 * R)
            q = Y[idx] * (2.0 * R * R)
            hq = 0.5 * q
            p3 = p * (1.0 / 3.0)
            disc = hq * hq + p3 * p3 * p3
            with np.errstate(invalid="ignore", divide="ignore"):
                sd = np.sqrt(disc)
                yc = np.cbrt(hq + sd) + np.cbrt(hq - sd)
                three = disc < 0.0                   # three real roots (then p < 0)
                if three.any():
                    rr = np.sqrt(-p3[three])
                    arg = np.clip(hq[three] / (rr * rr * rr), -1.0, 1.0)
                    yc[three] = 2.0 * rr * np.cos(np.arccos(arg) * (1.0 / 3.0))
            phi[idx] = np.arcsin(np.clip(yc * (1.0 / b), 0.0, 1.0))
    elif e2 < 0.0:
        np.minimum(phi, np.arcsin(np.minimum(b * Y / -e2, 1.0)), out=phi)
    return phi


def _foot_quadrant(X: np.ndarray, Y: np.ndarray, a: float, b: float, phi: np.ndarray | None,
                   n_iter: int, tol: float = 1e-8
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Newton iterations for the foot angle of points (X, Y) ≥ 0 on x²/a² + y²/b² = 1.

    The nearest point (a cos φ, b sin φ) of a first-quadrant point lies in the first quadrant,
    φ ∈ [0, π/2], where it is the only root of g(φ) = (e² cos φ − a X) sin φ + b Y cos φ
    (e² = a² − b²; g = −D'(φ) with D = ½‖p − X(φ)‖²) for X, Y > 0 (Eberly). Newton's method
    on g, safeguarded by bisection of a per-point bracket (from [0, π/2], narrowed by the sign
    of g at every iterate) whenever a Newton step leaves it; at most `n_iter` evaluations,
    iterating only the points not yet converged once they are few. A point has converged
    when its Newton step δ is below `tol` rad: that last step is applied to cos φ and sin φ
    to first order (error δ²/2), and leaves φ within O(δ²) of the root (quadratic
    convergence), i.e. to rounding for the default 1e-8. The cold start (``phi=None``) is
    :func:`_foot_start`.

    Returns
    -------
    phi, cos_phi, sin_phi, step : numpy.ndarray
        Foot angles in [0, π/2], their cosine and sine, and the last Newton step of each
        point, rad (its convergence measure; inf where the iterate is not a minimum of the
        distance).
    """
    e2 = (a - b) * (a + b)
    ax, by = a * X, b * Y
    if phi is None:
        phi = _foot_start(X, Y, a, b)
    else:
        phi = phi.copy()
    n = phi.size
    lo = np.zeros(n)
    hi = np.full(n, _HALF_PI)
    c = np.empty(n)
    s = np.empty(n)
    step = np.empty(n)
    dg = np.empty(n)
    # the active set: all points, then (once most have converged) the rest by index
    ia: np.ndarray | None = None
    ph, axa, bya, loa, hia = phi, ax, by, lo, hi
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(n_iter):
            ca = np.cos(ph)
            sa = np.sin(ph)
            m = axa - e2 * ca
            g = bya * ca - sa * m                       # g > 0 left of the root
            dga = ca * m
            dga += sa * (bya + e2 * sa)                 # = D''(φ), > 0 at a minimum
            st = g / dga                                # φ ← φ + st
            # the converged keep φ + st: cos, sin to first order in st
            cf = ca - sa * st
            sf = sa + ca * st
            if ia is None:
                c, s, step, dg = cf, sf, st, dga
                phi = ph + st
            else:
                c[ia], s[ia], step[ia], dg[ia] = cf, sf, st, dga
                phi[ia] = ph + st
            act = ~(np.abs(st) <= tol)                  # not converged (or NaN)
            n_act = int(np.count_nonzero(act))
            if n_act == 0 or k == n_iter - 1:
                break
            right = g < 0.0
            np.copyto(hia, ph, where=right)
            np.copyto(loa, ph, where=~right)
            new = ph + st
            out = ((new < loa) | (new > hia)) & act     # Newton left the bracket: bisect
            if out.any():
                np.copyto(new, 0.5 * (loa + hia), where=out)
            if 4 * n_act < new.size:                    # go on with the unconverged only
                sub = np.flatnonzero(act)
                ia = sub if ia is None else ia[sub]
                ph, axa, bya, loa, hia = new[sub], axa[sub], bya[sub], loa[sub], hia[sub]
            else:
                ph = new
    bad = ~(dg > 0.0)       # a maximum of the distance, or 0/0: report as not converged
    if bad.any():
        step = np.where(bad, np.inf, step)
    return phi, c, s, step


def _foot_angles(xl: np.ndarray, yl: np.ndarray, a: float, b: float,
                 *, n_newton: int = 40, phi0: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact nearest points (a cos φ, b sin φ) on x²/a² + y²/b² = 1 (a, b > 0) to (xl, yl).

    Safeguarded Newton iterations on the first-quadrant reflection (:func:`_foot_quadrant`,
    warm-started from `phi0`, first-quadrant foot angles of nearby parameters, if given)
    until every step is below 1e-8 rad (applied: exact to rounding); points that have not
    converged in `n_newton` steps (rare) go to the bracketing solver :func:`_foot_angles_bracket`.

    Returns
    -------
    phi, cos_phi, sin_phi : numpy.ndarray
        First-quadrant foot angles (of (|xl|, |yl|)), and the signed cosine and sine of the
        foot's parametric angle (the foot is (a cos φ, b sin φ) with these).
    """
    phi, c, s = _feet_exact(np.abs(xl), np.abs(yl), a, b, phi0, n_newton)
    return phi, np.copysign(c, xl), np.copysign(s, yl)


def _feet_newton(X: np.ndarray, Y: np.ndarray, a: float, b: float, phi: np.ndarray | None,
                 n_iter: int = 6
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The fast path of :func:`_feet_exact`: plain Newton on g(φ) (:func:`_foot_quadrant`)
    for all points at once, iterates clipped to [0, π/2], no per-point bookkeeping.

    Succeeds when, within `n_iter` steps, every step is at most ``_FOOT_TOL_FAST`` rad at a
    minimum of the distance (D'' > 0); that last step is applied, to cos and sin to second
    order. Newton converges quadratically there, so the angles are left within ≈ K·δ² of the
    roots (δ ≤ 1e-6, K = |g''/2g'| of order 1 away from the evolute's cusp): ~1e-12 rad. The
    distances are stationary in the foot angle, hence exact to rounding, and the Jacobian
    rows (the foot's normal) good to ~1e-12. None if some point has not converged: the caller
    takes the safeguarded path.
    """
    e2 = (a - b) * (a + b)
    ax = a * X
    by = b * Y
    if phi is None:
        phi = _foot_start(X, Y, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(n_iter):
            c = np.cos(phi)
            s = np.sin(phi)
            m = e2 * c
            np.subtract(ax, m, out=m)                   # a X − e² cos φ
            g = by * c
            g -= s * m                                  # g > 0 left of the root
            h = s * e2
            h += by
            h *= s
            h += c * m                                  # D''(φ), > 0 at a minimum
            g /= h                                      # the Newton step
            step = max(float(g.max()), -float(g.min()))
            if step <= _FOOT_TOL_FAST and float(h.min()) > 0.0:
                # cos and sin of φ + δ to second order (error δ³/6 ≤ 2e-19)
                h = g * g
                h *= -0.5
                h += 1.0
                cf = c * h
                cf -= s * g
                s *= h
                s += c * g
                g += phi
                return g, cf, s
            if not step < math.inf:                     # NaN or inf: safeguarded path
                return None
            g += phi
            phi = np.clip(g, 0.0, _HALF_PI, out=g)
    return None


def _feet_exact(X: np.ndarray, Y: np.ndarray, a: float, b: float, phi0: np.ndarray | None,
                n_newton: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-quadrant foot angles of (X, Y) ≥ 0, their cosines and sines, to rounding.

    Plain Newton for all points first (:func:`_feet_newton`); if any has not converged, the
    safeguarded, bracketed iteration (:func:`_foot_quadrant`, from the same start) and, for
    what is left, the bracketing solver (:func:`_foot_angles_bracket`).
    """
    fast = _feet_newton(X, Y, a, b, phi0)
    if fast is not None:
        return fast
    phi, c, s, step = _foot_quadrant(X, Y, a, b, phi0, n_newton, _FOOT_TOL)
    hard = ~(np.abs(step) <= _FOOT_TOL)
    if hard.any():
        idx = np.flatnonzero(hard)
        _, ch, sh = _foot_angles_bracket(X[idx], Y[idx], a, b)
        c, s, phi = c.copy(), s.copy(), phi.copy()
        c[idx], s[idx] = ch, sh
        phi[idx] = np.arctan2(sh, ch)
    return phi, c, s


def _foot_angles_bracket(xl: np.ndarray, yl: np.ndarray, a: float, b: float,
                         *, max_iter: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact nearest points (a cos φ, b sin φ) on x²/a² + y²/b² = 1 (a ≥ b > 0) to (xl, yl),
    for any point (the robust, slower path of :func:`_foot_angles`).

    The foot point is (a² x/(t + a²), b² y/(t + b²)) with t the unique root t > −b² of
    S(t) = (a x/(t + a²))² + (b y/(t + b²))² = 1 on the first-quadrant reflection (|x|, |y|)
    (Eberly), which makes it the global nearest point. Two iterates bracket the root:
    Newton's method on ψ(t) = 1 − S(t)^(−1/2) from the left, and the chord (secant) through
    the two brackets from the right. ψ is decreasing and convex (1/√S is a power mean of
    order −2 of affine functions of t, hence concave — the trust-region secular-equation trick
    of Moré & Sorensen), so the Newton iterates stay left of the root and the chord roots
    stay right of it, and both converge monotonically. The left start is the largest of
    −b² + b·y, −a² + a·x (both left of the root) and, for inside points, a Newton step from
    t = 0; the right start is √(a²x² + b²y²) − b² (S ≤ (a²x² + b²y²)/(t + b²)²). Points on
    the major axis inside the evolute (y = 0, x < (a² − b²)/a) are solved in closed form.

    Returns
    -------
    phi, cos_phi, sin_phi : numpy.ndarray
        Parametric angles of the foot points and their cosines and sines.
    """
    x, y = np.abs(xl), np.abs(yl)
    e2 = (a - b) * (a + b)
    ax, by = a * x, b * y
    # unknown w = t + b² > 0 (no cancellation near the pole t = −b²): u1 = w + e2, u2 = w
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        q1 = (x / a) ** 2 + (y / b) ** 2       # = S(w = b²)
        w_lo = np.maximum(by, ax - e2)
        g = (x / (a * a)) ** 2 + (y / (b * b)) ** 2   # = −S'/2 at w = b²
        w_in = b * b + q1 * (np.sqrt(q1) - 1.0) / g
        wl = np.where(q1 >= 1.0, np.maximum(w_lo, b * b),
                      np.maximum(w_lo, np.nan_to_num(w_in, nan=-np.inf)))
        wr = np.maximum(np.hypot(ax, by), wl)

        def psi(w: np.ndarray) -> tuple[np.ndarray, ...]:
            u1 = w + e2
            r1s = (ax / u1) ** 2
            r2s = (by / w) ** 2
            sq = r1s + r2s
            return 1.0 - 1.0 / np.sqrt(sq), sq, r1s / u1 + r2s / w, r1s, r2s

        def bounds(r1s: np.ndarray, r2s: np.ndarray, upper: bool) -> np.ndarray:
            # from 1/h1² + 1/h2² = 1 with h1 = (w + e2)/(a x), h2 = w/(b y) both increasing:
            # evaluated left of the root these give upper bounds, right of it lower bounds
            inf = np.inf if upper else -np.inf
            wa = np.where(r2s < 1.0, ax / np.sqrt(1.0 - r2s) - e2, inf)
            wb = np.where(r1s < 1.0, by / np.sqrt(1.0 - r1s), inf)
            return np.minimum(wa, wb) if upper else np.maximum(wa, wb)

        pl, sq, df, r1s, r2s = psi(wl)
        wr = np.maximum(np.minimum(wr, bounds(r1s, r2s, True)), wl)
        for _ in range(max_iter):
            pr, _, _, q1s, q2s = psi(wr)
            pl = np.maximum(pl, 0.0)
            pr = np.minimum(pr, 0.0)
            # Newton from the left: step = −ψ/ψ', ψ' = −S^(−3/2)·df
            wn = wl + np.where(df > 0.0, pl * sq * np.sqrt(sq) / df, 0.0)
            # chord through (wl, pl), (wr, pr): right of the root
            den = pl - pr
            ws = np.where(den > 0.0, wl + pl * (wr - wl) / den, wr)
            wl_new = np.maximum(np.maximum(wn, bounds(q1s, q2s, False)), wl)
            wr = np.maximum(np.minimum(ws, wr), wl_new)
            wl = np.minimum(wl_new, wr)
            if not np.any(wr - wl > 4e-16 * wr):
                break
            pl, sq, df, r1s, r2s = psi(wl)
            wr = np.maximum(np.minimum(wr, bounds(r1s, r2s, True)), wl)
        pr, _, _, _, _ = psi(wr)
        pl, _, _, _, _ = psi(wl)
        w = np.where(np.abs(pr) < np.abs(pl), wr, wl)
        cphi = ax / (w + e2)
        sphi = by / w
    on_minor = x == 0.0                  # nearest is the minor vertex (a ≥ b)
    cphi = np.where(on_minor, 0.0, cphi)
    sphi = np.where(on_minor, 1.0, sphi)
    axis_in = (y == 0.0) & (ax < e2)
    if np.any(axis_in):
        ca = ax / e2
        cphi = np.where(axis_in, ca, cphi)
        sphi = np.where(axis_in, np.sqrt(np.maximum(1.0 - ca * ca, 0.0)), sphi)
    nrm = np.hypot(cphi, sphi)
    cphi = np.copysign(cphi / nrm, xl)
    sphi = np.copysign(sphi / nrm, yl)
    return np.arctan2(sphi, cphi), cphi, sphi


def _foot_local(xl: np.ndarray, yl: np.ndarray, a: float,
                b: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact nearest points (fx, fy) on x²/a² + y²/b² = 1 (a ≥ b ≥ 0), local frame."""
    if b <= 0.0:
        fx = np.clip(xl, -a, a)
        return fx, np.zeros_like(fx)
    _, c, s = _foot_angles(xl, yl, a, b)
    return a * c, b * s


def _local(x: np.ndarray, y: np.ndarray, p: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Points in the frame of ellipse p = (cx, cy, a, b, θ): (xl, yl, cos θ, sin θ)."""
    c, s = math.cos(p[4]), math.sin(p[4])
    du = x - p[0]
    dv = y - p[1]
    xl = c * du
    xl += s * dv
    dv *= c
    du *= s
    dv -= du
    return xl, dv, c, s


def _rj_from_feet(xl: np.ndarray, yl: np.ndarray, cq: np.ndarray, sq: np.ndarray, a: float,
                  b: float, c: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed residuals and Jacobian rows (5, n) from first-quadrant foot cosines/sines.

    ∂d/∂p = −n·∂X/∂p at the (fixed) foot point X, n its unit outward normal there,
    ∝ (b cos φ, a sin φ) in the ellipse's frame.
    """
    X = np.abs(xl)
    Y = np.abs(yl)
    nx = b * cq
    ny = a * sq
    nn = np.sqrt(nx * nx + ny * ny)
    nx /= nn
    ny /= nn
    r = nx * (X - a * cq)
    r += ny * (Y - b * sq)
    Jt = np.empty((5, xl.size))
    nxs = np.copysign(nx, xl)
    nys = np.copysign(ny, yl)
    np.multiply(s, nys, out=Jt[0])
    Jt[0] -= c * nxs
    np.multiply(-s, nxs, out=Jt[1])
    Jt[1] -= c * nys
    np.multiply(nx, cq, out=Jt[2])
    np.negative(Jt[2], out=Jt[2])
    np.multiply(ny, sq, out=Jt[3])
    np.negative(Jt[3], out=Jt[3])
    t4 = (b * nx) * sq
    t4 -= (a * ny) * cq
    np.multiply(t4, np.copysign(1.0, xl * yl), out=Jt[4])
    return r, Jt


def _residuals_jacobian(x: np.ndarray, y: np.ndarray, p: np.ndarray,
                        phi0: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed orthogonal residuals of points (x, y) from ellipse p = (cx, cy, a, b, θ) (exact
    foot points, :func:`_foot_angles`) and their Jacobian (n, 5):
    ∂d/∂p = −n·∂X/∂p at the (fixed) foot point X, n its unit normal there. Also returns the
    first-quadrant foot angles φ (to warm-start the next call through `phi0`).
    """
    xl, yl, c, s = _local(x, y, p)
    a, b = float(p[2]), float(p[3])
    phi, cp, sp = _foot_angles(xl, yl, a, b, phi0=phi0)
    r, Jt = _rj_from_feet(xl, yl, np.abs(cp), np.abs(sp), a, b, c, s)
    return r, Jt.T, phi


def _sampson_residuals_jacobian(x: np.ndarray, y: np.ndarray, p: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """First-order (Sampson) orthogonal distances F/‖∇F‖ of (x, y) from p = (cx, cy, a, b, θ),
    F = (xl/a)² + (yl/b)² − 1, and their first-order Jacobian rows (5, n), (∂F/∂p)/‖∇F‖.

    Exact to first order in distance / curvature radius: on the curve the residuals vanish and
    the rows equal the exact orthogonal-distance Jacobian.
    """
    xl, yl, c, s = _local(x, y, p)
    a, b = float(p[2]), float(p[3])
    ia2, ib2 = 1.0 / (a * a), 1.0 / (b * b)
    gx = xl * ia2          # ½ ∂F/∂xl
    gy = yl * ib2          # ½ ∂F/∂yl
    gn = np.sqrt(gx * gx + gy * gy)
    F = xl * gx
    F += yl * gy
    F -= 1.0
    inv = 0.5 / gn
    r = F * inv
    Jt = np.empty((5, x.size))
    gx *= 2.0 * inv        # ∂F/∂xl / ‖∇F‖
    gy *= 2.0 * inv
    # xl = c du + s dv, yl = −s du + c dv, du = x − cx: ∂xl/∂cx = −c, ∂yl/∂cx = s, ...
    np.multiply(s, gy, out=Jt[0])
    Jt[0] -= c * gx
    np.multiply(-s, gx, out=Jt[1])
    Jt[1] -= c * gy
    np.multiply(gx, xl, out=Jt[2])
    Jt[2] *= -1.0 / a      # ∂F/∂a = −2 xl²/a³
    np.multiply(gy, yl, out=Jt[3])
    Jt[3] *= -1.0 / b
    np.multiply(gx, yl, out=Jt[4])     # ∂xl/∂θ = yl, ∂yl/∂θ = −xl
    Jt[4] -= gy * xl
    return r, Jt


def _sampson_gram(xy: np.ndarray, p: np.ndarray | list[float]) -> np.ndarray:
    """G = A·Aᵀ (6×6) for A = [J; r] of the first-order distances of
    :func:`_sampson_residuals_jacobian` (same quantities), from one (6, n) product.

    With (u, v) = (xl/a², yl/b²) = ½∇F and ν = 1/‖(u, v)‖: r = ½F·ν and
    J = ν·(−c u + s v, −s u − c v, −u xl/a, −v yl/b, u yl − v xl), a fixed mix of the rows
    B = ν·(u, v, u xl, v yl, u yl − v xl) and r.
    """
    cx, cy, a, b, th = p.tolist() if isinstance(p, np.ndarray) else p
    c0, s0 = math.cos(th), math.sin(th)
    loc = np.array([[c0, s0], [-s0, c0]]) @ xy
    loc -= np.array([[c0 * cx + s0 * cy], [c0 * cy - s0 * cx]])
    uv = loc * np.array([[1.0 / (a * a)], [1.0 / (b * b)]])
    B = np.empty((6, xy.shape[1]))
    sq = uv * uv
    nu = np.sqrt(sq[0] + sq[1])
    np.divide(1.0, nu, out=nu)
    np.multiply(uv, nu, out=B[0:2])
    np.multiply(B[0:2], loc, out=B[2:4])
    np.multiply(B[0], loc[1], out=B[4])
    B[4] -= B[1] * loc[0]
    F = np.add(B[2], B[3], out=B[5])           # ν (u xl + v yl) = ν (F + 1)
    F -= nu
    F *= 0.5                                     # r = ½ F ν
    L = np.zeros((6, 6))
    L[0, 0], L[0, 1], L[1, 0], L[1, 1] = -c0, s0, -s0, -c0
    L[2, 2], L[3, 3], L[4, 4], L[5, 5] = -1.0 / a, -1.0 / b, 1.0, 1.0
    return L @ (B @ B.T) @ L.T


def _covariance(J: np.ndarray | None, ssr: float, n: int, *, H: np.ndarray | None = None
                ) -> np.ndarray | None:
    """σ̂²·(JᵀJ)⁻¹ with σ̂² = SSR/(n − 5); θ's variance is inf where θ is not determined.

    `J` is the (n, 5) Jacobian; or pass ``H = JᵀJ`` (then `J` is ignored). None if the
    covariance is undefined (non-finite or singular).
    """
    if H is None:
        H = J.T @ J
    sigma2 = ssr / (n - 5)
    Hl = H.tolist()
    if not math.isfinite(sum(map(sum, Hl))):
        return None
    if Hl[4][4] <= 1e-14 * max(Hl[0][0], Hl[1][1], Hl[2][2], Hl[3][3], 1e-300):
        cov = np.zeros((5, 5))
        try:
            cov[:4, :4] = sigma2 * np.linalg.inv(H[:4, :4])
        except np.linalg.LinAlgError:
            return None
        cov[4, 4] = math.inf
        if not math.isfinite(float(cov[:4, :4].sum())):
            return None
        return cov
    try:
        cov = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return None
    cov += cov.T
    cov *= 0.5 * sigma2
    if not math.isfinite(float(cov.sum())):
        return None
    return cov


@dataclass(frozen=True)
class _Prepared:
    x: np.ndarray           # centred, scaled coordinates (views of the rows of xy)
    y: np.ndarray
    xy: np.ndarray          # (2, n)
    mu: np.ndarray          # centre of the points, px
    scale: float            # px per normalised unit
    span: float             # bounding-box diagonal, px


def _prepare(points: np.ndarray, cfg: EllipseFitConfig) -> _Prepared | FitFailure:
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        return FitFailure("points are not numeric")
    if pts.ndim != 2 or pts.shape[1] != 2:
        return FitFailure(f"points must have shape (n, 2), got {pts.shape}")
    n = pts.shape[0]
    if n < cfg.min_points:
        return FitFailure(f"too few points ({n} < {cfg.min_points})")
    q = np.ascontiguousarray(pts.T)          # (2, n): rows u and v
    lo, hi = q.min(axis=1).tolist(), q.max(axis=1).tolist()
    if not all(map(math.isfinite, lo + hi)):   # (NaN propagates through min and max)
        return FitFailure("non-finite point coordinates (NaN or inf)")
    span = math.hypot(hi[0] - lo[0], hi[1] - lo[1])
    if not math.isfinite(span):
        return FitFailure("points span an overflowing range")
    # centre on the mean (first on the box centre: the sums cannot overflow then)
    q -= np.array([[0.5 * (lo[0] + hi[0])], [0.5 * (lo[1] + hi[1])]])
    m = q.sum(axis=1) * (1.0 / n)
    q -= m[:, None]
    mu = np.array([0.5 * (lo[0] + hi[0]) + float(m[0]), 0.5 * (lo[1] + hi[1]) + float(m[1])])
    x, y = q[0], q[1]
    scale = math.sqrt(float(x @ x + y @ y) / n)
    if not scale > 0.0 or not math.isfinite(scale):
        return FitFailure("all points coincide")
    q *= 1.0 / scale
    return _Prepared(x=x, y=y, xy=q, mu=mu, scale=scale, span=span)


# pairs (i, j) of (x, y, 1) whose products are the design matrix columns x², xy, y², x, y, 1
_DESIGN_I = np.array([0, 0, 1, 0, 1, 2])
_DESIGN_J = np.array([0, 1, 1, 2, 2, 2])


def _largest_real_eigenpair(M: np.ndarray) -> tuple[float, np.ndarray] | None:
    """The largest real eigenvalue of a real 3×3 matrix with real spectrum, and its eigenvector.

    Closed form: the characteristic cubic solved by the trigonometric method (three real
    roots), polished by Newton's method, the eigenvector as the largest cross product of two
    rows of M − λI. None if the spectrum is not (numerically) real or the vector degenerates.
    """
    m = M.tolist()
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = m
    tr = a00 + a11 + a22
    c1 = (a00 * a11 - a01 * a10) + (a00 * a22 - a02 * a20) + (a11 * a22 - a12 * a21)
    det = (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
           + a02 * (a10 * a21 - a11 * a20))
    # λ³ − tr λ² + c1 λ − det = 0; λ = μ + tr/3: μ³ + p μ + q = 0
    sh = tr / 3.0
    p = c1 - tr * sh
    q = -det + sh * (c1 - 2.0 * sh * sh)
    scale = max(abs(a) for row in m for a in row)
    if not (p < 0.0 and math.isfinite(p) and math.isfinite(q)) or scale == 0.0:
        return None
    r = math.sqrt(-p / 3.0)
    arg = max(-1.0, min(1.0, -q / (2.0 * r ** 3)))
    lam = sh + 2.0 * r * math.cos(math.acos(arg) / 3.0)
    for _ in range(3):     # Newton polish on the cubic
        f = ((lam - tr) * lam + c1) * lam - det
        df = (3.0 * lam - 2.0 * tr) * lam + c1
        if df == 0.0:
            break
        dl = f / df
        lam -= dl
        if abs(dl) <= 1e-15 * scale:
            break
    r0 = (a00 - lam, a01, a02)
    r1 = (a10, a11 - lam, a12)
    r2 = (a20, a21, a22 - lam)

    def cross(u: tuple, v: tuple) -> tuple[float, float, float]:
        return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])

    best, bn = None, 0.0
    for u, v in ((r0, r1), (r0, r2), (r1, r2)):
        w = cross(u, v)
        wn = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
        if wn > bn:
            best, bn = w, wn
    if best is None or not bn > 0.0 or not math.isfinite(bn):
        return None
    return lam, np.array(best) / math.sqrt(bn)


def _sym3_eigvals(a00: float, a01: float, a02: float, a11: float, a12: float,
                  a22: float) -> tuple[float, float, float]:
    """Eigenvalues (ascending) of a real symmetric 3×3 matrix (trigonometric closed form)."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    if p2 == 0.0:
        return q, q, q
    p = math.sqrt(p2 / 6.0)
    b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    detb = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
            + b02 * (b01 * b12 - b11 * b02))
    phi = math.acos(max(-1.0, min(1.0, 0.5 * detb))) / 3.0
    e_hi = q + 2.0 * p * math.cos(phi)
    e_lo = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return e_lo, 3.0 * q - e_lo - e_hi, e_hi


def _direct_normalised(pr: _Prepared, cfg: EllipseFitConfig
                       ) -> tuple[float, float, float, float, float] | FitFailure:
    """Halir–Flusser direct fit on the prepared coordinates → normalised parameters.

    The scatter matrix S = DᵀD of the design matrix D = (x², xy, y², x, y, 1) is one (n, 6)
    product; the 3×3 algebra of the reduced problem is done on Python floats.
    """
    x, y = pr.x, pr.y
    n = x.size
    P = np.empty((n, 3))
    P[:, 0] = x
    P[:, 1] = y
    P[:, 2] = 1.0
    D = P[:, _DESIGN_I] * P[:, _DESIGN_J]
    S = (D.T @ D).tolist()
    S1 = [row[:3] for row in S[:3]]
    S2 = [row[3:] for row in S[:3]]
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = (row[3:] for row in S[3:])
    # collinear: the 2×2 scatter of the points is singular (S3 = [[Σx², Σxy, Σx], ...])
    tr = s00 + s11
    if s00 * s11 - s01 * s01 <= cfg.degenerate_rtol * tr * tr:
        return FitFailure("points are collinear")
    # rank S = 3 + rank of the Schur complement M' = S1 − S2 S3⁻¹ S2ᵀ (PSD): five points in
    # general position need rank 5, i.e. two non-negligible eigenvalues of M'
    c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
    c11, c12, c22 = s00 * s22 - s02 * s02, s01 * s02 - s00 * s12, s00 * s11 - s01 * s01
    det3 = s00 * c00 + s01 * c01 + s02 * c02
    if not det3 > 0.0:
        return FitFailure("points are collinear")
    inv = ((c00, c01, c02), (c01, c11, c12), (c02, c12, c22))
    # T = −S3⁻¹ S2ᵀ (3×3), rows of T·a give the linear part (D, E, F) from (A, B, C)
    T = [[-(iv[0] * s2[0] + iv[1] * s2[1] + iv[2] * s2[2]) / det3 for s2 in S2] for iv in inv]
    t0, t1, t2 = T
    Mp = [[s1[j] + s2[0] * t0[j] + s2[1] * t1[j] + s2[2] * t2[j] for j in range(3)]
          for s1, s2 in zip(S1, S2)]
    ev = _sym3_eigvals(Mp[0][0], 0.5 * (Mp[0][1] + Mp[1][0]), 0.5 * (Mp[0][2] + Mp[2][0]),
                       Mp[1][1], 0.5 * (Mp[1][2] + Mp[2][1]), Mp[2][2])
    s_max = max(S[0][0], S[1][1], S[2][2], S[3][3], S[4][4], S[5][5])
    if ev[1] <= cfg.degenerate_rtol * s_max:
        return FitFailure("degenerate points (fewer than 5 distinct points in general position)")
    # premultiply by C1⁻¹ with C1 = [[0, 0, 2], [0, −1, 0], [2, 0, 0]]
    M = np.array([[0.5 * v for v in Mp[2]], [-v for v in Mp[1]], [0.5 * v for v in Mp[0]]])
    # the ellipse is the eigenvector with 4AC − B² > 0: the one of the largest eigenvalue
    # (Fitzgibbon: exactly one eigenvalue ≥ 0); closed form, np.linalg.eig if that fails
    pair = _largest_real_eigenpair(M)
    a1 = None
    if pair is not None:
        v = pair[1].tolist()
        if 4.0 * v[0] * v[2] - v[1] ** 2 > 0.0:
            a1 = v
    if a1 is None:
        w, V = np.linalg.eig(M)
        V = np.real(V)
        w = np.real(w)
        cond = 4.0 * V[0] * V[2] - V[1] ** 2
        ok = cond > 0.0
        if not np.any(ok):
            return FitFailure("direct fit found no ellipse (no eigenvector with 4AC − B² > 0)")
        # with exact data several may qualify by rounding: take the smallest algebraic residual
        idx = np.flatnonzero(ok)
        idx = idx[np.argmin(np.abs(w[idx]))] if idx.size > 1 else idx[0]
        a1 = V[:, idx].tolist()
    lin = [t[0] * a1[0] + t[1] * a1[1] + t[2] * a1[2] for t in T]
    try:
        params = _conic_to_params_floats(*a1, *lin)
    except ValueError as exc:
        return FitFailure(f"direct fit is not an ellipse: {exc}")
    return params


def _ams_normalised(pr: _Prepared) -> np.ndarray | None:
    """Taubin-like AMS fit (``cv2.fitEllipseAMS``, float32) of the prepared coordinates as
    normalised parameters (GUIDE §1 through :meth:`Ellipse.from_cv2_box`), or None if it
    gives no proper ellipse. Near maximum likelihood (GUIDE §6: b/a 0.08 ring 0.0013 vs 0.0012;
    Fitzgibbon 0.0046), it starts the refinement a step or more closer than the direct fit;
    its float32 rounding (~1e-7 relative) is removed by the refinement's first step.
    """
    import cv2

    try:
        (cx, cy), (w, h), ang = cv2.fitEllipseAMS(pr.xy.T.astype(np.float32))
    except cv2.error:
        return None
    if not (w > 0.0 and h > 0.0 and math.isfinite(w + h + cx + cy + ang)):
        return None
    if max(w, h) > 2.0 * _AMS_MAX_AXIS or min(w, h) < 2e-6 * max(w, h):
        return None
    th = math.radians(ang)
    if h > w:                                  # a ≥ b: the major axis along θ
        w, h, th = h, w, th + _HALF_PI
    return np.array([cx, cy, 0.5 * w, 0.5 * h, th % math.pi])


def _denormalise(pn: np.ndarray, pr: _Prepared) -> np.ndarray:
    s = pr.scale
    return np.array([pr.mu[0] + s * pn[0], pr.mu[1] + s * pn[1], s * pn[2], s * pn[3], pn[4]])


def _direct_start(points: np.ndarray, cfg: EllipseFitConfig
                  ) -> tuple[_Prepared, np.ndarray] | FitFailure:
    """Guarded, normalised points and the direct fit's parameters on them (or the failure)."""
    pr = _prepare(points, cfg)
    if isinstance(pr, FitFailure):
        return pr
    pn = _direct_normalised(pr, cfg)
    if isinstance(pn, FitFailure):
        return pn
    return pr, np.array(pn)


def _finish(pn: np.ndarray, pr: _Prepared, cfg: EllipseFitConfig, method: str,
            r: np.ndarray | None = None, J: np.ndarray | None = None, *,
            ssr: float | None = None, H: np.ndarray | None = None,
            exact: bool = True) -> EllipseFit | FitFailure:
    """Build the EllipseFit (rms, cov in px) from normalised parameters, guarding everything.

    Residuals and Jacobian: given (`r`, `J`, or `ssr` and ``H = JᵀJ``), or computed at `pn`,
    exactly (`exact`) or to first order (Sampson).
    """
    n = pr.x.size
    if ssr is None or H is None:
        if r is None or J is None:
            if exact:
                r, J, _ = _residuals_jacobian(pr.x, pr.y, pn)
                H = J.T @ J
            else:
                G = _sampson_gram(pr.xy, pn)
                H, r = G[:5, :5], None
                ssr = float(G[5, 5])
        else:
            H = J.T @ J
        if r is not None:
            ssr = float(r @ r)
    if not math.isfinite(ssr):
        return FitFailure(f"{method} fit: non-finite residuals")
    cov_n = _covariance(None, ssr, n, H=H)  # type: ignore[arg-type]
    if cov_n is None:
        return FitFailure(f"{method} fit: singular Jacobian (covariance undefined)")
    p = _denormalise(pn, pr)
    if not np.all(np.isfinite(p)):
        return FitFailure(f"{method} fit: non-finite parameters")
    if p[2] > cfg.max_axis_span * max(pr.span, 1e-300):
        return FitFailure(f"absurd axes: a = {p[2]:.3g} px for points spanning {pr.span:.3g} px")
    if not p[3] > 0.0:
        return FitFailure(f"{method} fit: degenerate minor axis (b = {p[3]!r})")
    s = pr.scale
    if math.isfinite(cov_n[4, 4]):
        cov = cov_n * _cov_scale(s)
    else:
        cov = _scale_inf_cov(cov_n, np.array([s, s, s, s, 1.0]))
    ell = Ellipse(*p)
    return EllipseFit(ellipse=ell, rms=math.sqrt(max(ssr, 0.0) / n) * s, cov=cov, n_points=n,
                      method=method)


def _cov_scale(s: float) -> np.ndarray:
    d = np.array([s, s, s, s, 1.0])
    return np.outer(d, d)


def _scale_inf_cov(cov_n: np.ndarray, dsc: np.ndarray) -> np.ndarray:
    cov = np.zeros((5, 5))
    cov[:4, :4] = cov_n[:4, :4] * np.outer(dsc[:4], dsc[:4])
    cov[4, 4] = math.inf
    return cov


def _damped_step(H: list[list[float]], g: list[float], lam: float) -> list[float] | None:
    """δ = −(H + λ·D)⁻¹·g for a symmetric 5×5 H (nested lists), D = diag(H) floored at
    1e-12·trace(H), by a Cholesky factorisation on Python floats (cheaper than numpy's
    LAPACK call at this size); None if H + λ·D is not (numerically) positive definite.
    """
    A = [row[:] for row in H]
    if lam > 0.0:
        fl = 1e-12 * (A[0][0] + A[1][1] + A[2][2] + A[3][3] + A[4][4])
        for i in range(5):
            A[i][i] += lam * max(A[i][i], fl)
    L = [[0.0] * 5 for _ in range(5)]
    for j in range(5):
        Lj = L[j]
        s = A[j][j]
        for k in range(j):
            s -= Lj[k] * Lj[k]
        if not s > 0.0:
            return None
        d = math.sqrt(s)
        Lj[j] = d
        for i in range(j + 1, 5):
            Li = L[i]
            t = A[i][j]
            for k in range(j):
                t -= Li[k] * Lj[k]
            Li[j] = t / d
    z = [0.0] * 5
    for i in range(5):
        Li = L[i]
        t = -g[i]
        for k in range(i):
            t -= Li[k] * z[k]
        z[i] = t / Li[i]
    out = [0.0] * 5
    for i in range(4, -1, -1):
        t = z[i]
        for k in range(i + 1, 5):
            t -= L[k][i] * out[k]
        out[i] = t / L[i][i]
    if not all(map(math.isfinite, out)):
        return None
    return out


def _quad5(H: list[list[float]], d: list[float]) -> float:
    """dᵀ·H·d for a 5×5 H and a 5-vector d (nested lists)."""
    return sum(di * (h[0] * d[0] + h[1] * d[1] + h[2] * d[2] + h[3] * d[3] + h[4] * d[4])
               for di, h in zip(d, H))


class _Evaluator:
    """Orthogonal residuals and their Jacobian for the refinement, with the feet iterated.

    ``evaluate(q, phi)`` puts the foot points at the first-quadrant angles `phi` (the cold
    start :func:`_foot_start` if None) and returns (G, phi_next, foot_step):

    - G = A·Aᵀ (6×6) for A = [J; r], the Jacobian rows (5, n) and the signed orthogonal
      residuals, so JᵀJ = G[:5, :5], Jᵀr = G[:5, 5] and SSR = G[5, 5]. A is a fixed linear
      mix L·B of six per-point rows B, so G = L·(B·Bᵀ)·Lᵀ costs one (6, n) product.
    - phi_next: `phi` after one Newton step on the foot equation at `q`
      (:func:`_foot_quadrant`'s g), safeguarded: steps clipped to ±0.25 rad, a step of
      0.1 rad toward the root (the sign of g) where the iterate is not a minimum of the
      distance, angles clipped to [0, π/2].
    - foot_step: the largest |Newton step|, rad, or inf if any iterate is not a minimum. At
      most 1e-8 rad, `phi` is within O(1e-8) of the exact feet, so the distances are exact
      to rounding and the Jacobian to ~1e-8 (relative).

    ``exact=True`` solves the feet to rounding first (:func:`_feet_exact`, warm-started).
    """

    def __init__(self, xy: np.ndarray) -> None:
        self.xy = xy
        self.B = np.empty((6, xy.shape[1]))
        self.W = np.empty((8, xy.shape[1]))
        self.L = np.zeros((6, 6))
        self.L[5, 5] = 1.0

    def evaluate(self, q: np.ndarray | list[float], phi: np.ndarray | None, *,
                 exact: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, float]:
        """(G, phi_next, foot_step) at parameters `q` (call inside ``np.errstate``, see
        :func:`_refine`: degenerate points divide by zero harmlessly)."""
        B = self.B
        cx, cy, a, b, th = q.tolist() if isinstance(q, np.ndarray) else q
        c0, s0 = math.cos(th), math.sin(th)
        e2 = (a - b) * (a + b)
        loc = np.array([[c0, s0], [-s0, c0]]) @ self.xy      # rows xl, yl
        loc -= np.array([[c0 * cx + s0 * cy], [c0 * cy - s0 * cx]])
        XY = np.abs(loc)
        X, Y = XY[0], XY[1]
        if exact:
            phi, c, s = _feet_exact(X, Y, a, b, phi)
            phi_next, fstep = phi, 0.0
        else:
            if phi is None:
                phi = _foot_start(X, Y, a, b)
            W = self.W
            c = np.cos(phi, out=W[0])
            s = np.sin(phi, out=W[1])
            m = np.multiply(X, a, out=W[2])
            m -= np.multiply(c, e2, out=W[3])            # a X − e² cos
            by = np.multiply(Y, b, out=W[3])
            bc = np.multiply(by, c, out=W[4])            # b Y cos
            sm = np.multiply(s, m, out=W[5])
            g = np.subtract(bc, sm, out=W[6])            # −D'(φ): > 0 left of the root
            h = np.multiply(s, e2, out=W[7])
            h += by
            h *= s
            m *= c
            h += m                                       # D''(φ), > 0 at a minimum
            # Halley: the Newton step g/D'' over 1 + (g/D'')·D'''/(2 D''), with
            # D''' = b Y c − s m + 3 e² s c (the Newton step where that factor is below ½)
            d3 = np.subtract(bc, sm, out=W[4])
            sc = np.multiply(s, c, out=W[5])
            sc *= 3.0 * e2
            d3 += sc
            g /= h                                       # the Newton step
            d3 *= g
            d3 /= h
            d3 *= 0.5
            d3 += 1.0
            np.maximum(d3, 0.5, out=d3)
            g /= d3
            fstep = max(float(g.max()), -float(g.min()))
            if not (fstep <= _FOOT_TOL and float(h.min()) > 0.0):
                fstep = math.inf
                if not float(h.min()) > 0.0:   # not at a minimum: 0.1 rad toward the root
                    bad = ~(h > 0.0)
                    np.copyto(g, np.copysign(0.1, g * h), where=bad)
                g = g + phi
                # no step goes more than half way to a bound of [0, π/2]
                lo = 0.5 * phi
                phi_next = np.clip(g, lo, lo + 0.5 * _HALF_PI, out=g)
            else:
                phi_next = phi + g
        # B = [cos·ν, sin·ν, cos²·ν, sin²·ν, cos·sin·ν, r] with signed (cos, sin) of the
        # foot, ν = 1/‖(b cos, a sin)‖; outward unit normal n = (b cos, a sin)·ν in the
        # ellipse's frame; r = n·(p − foot) = (b cos X + a sin Y − a b)·ν (cos² + sin² = 1)
        c2 = c * c
        s2 = s * s
        w = c2 * (b * b)
        w += s2 * (a * a)
        nu = np.sqrt(w, out=w)
        np.divide(1.0, nu, out=nu)
        np.multiply(c2, nu, out=B[2])
        np.multiply(s2, nu, out=B[3])
        r = np.multiply(c, X, out=B[5])
        r *= b
        r += np.multiply(s, Y, out=c2) * a
        r -= a * b
        r *= nu
        np.copysign(c, loc[0], out=c2)
        np.multiply(c2, nu, out=B[0])
        np.copysign(s, loc[1], out=s2)
        np.multiply(s2, nu, out=B[1])
        np.multiply(B[0], s2, out=B[4])
        # A = L·B: ∂d/∂p = −n·∂X/∂p at the fixed foot: ∂d/∂cx = −c0 n_x + s0 n_y,
        # ∂d/∂cy = −s0 n_x − c0 n_y, ∂d/∂a = −n_x cos, ∂d/∂b = −n_y sin,
        # ∂d/∂θ = n_x f_y − n_y f_x = −(a² − b²) cos sin ν
        L = self.L
        L[0, 0], L[0, 1], L[1, 0], L[1, 1] = -c0 * b, s0 * a, -s0 * b, -c0 * a
        L[2, 2], L[3, 3], L[4, 4] = -b, -a, -e2
        G = L @ (B @ B.T) @ L.T
        return G, phi_next, fstep


def _predicted_small(step2: float, prev_step2: float, tol2: float) -> bool:
    """Whether the steps still to come are predicted below the tolerance: for linear
    convergence at the observed rate ρ = √(step2 / prev_step2) ≤ 0.3 (fast), the distance
    left after this step, ρ/(1 − ρ) times this step, in the same norm, is at most √tol2."""
    if not prev_step2 < math.inf or not prev_step2 > 0.0:
        return False
    rho2 = step2 / prev_step2
    if rho2 > 0.09:
        return False
    rho = math.sqrt(rho2)
    return step2 * rho2 <= tol2 * (1.0 - rho) ** 2


def _refine(pr: _Prepared, p0: np.ndarray, cfg: EllipseFitConfig
            ) -> tuple[np.ndarray, float, np.ndarray] | str:
    """Levenberg–Marquardt on orthogonal distances over normalised (cx, cy, a, b, θ).

    The damping falls tenfold per accepted step, to plain Gauss–Newton. By default
    (``cfg.max_joint_evaluations = 0``) every evaluation solves the feet exactly,
    warm-started from the previous evaluation's (:func:`_feet_exact`). Otherwise the feet
    are first iterated along with the parameters (:class:`_Evaluator`): one safeguarded
    Halley step on every foot per evaluation; a step is accepted when the sum of squares
    falls, and when it does not while the feet have not converged they are iterated at the
    current parameters first (then the step is damped); after `cfg.max_joint_evaluations`
    evaluations it goes on with exact feet. The iteration stops when the step δ is small,
    δᵀ·JᵀJ·δ ≤ tol²·σ̂² (or, with ``cfg.predict_stop``, the steps to come predicted from
    the linear rate of the last two, :func:`_predicted_small`), at an evaluation whose feet
    have all converged (so its distances, JᵀJ and Jᵀr are exact). The last step is
    applied, with the sum of squares of the linear model, ‖r + Jδ‖² = SSR − δᵀ·JᵀJ·δ (exact
    to second order in δ), and JᵀJ of the last evaluation. Returns (p, SSR, JᵀJ) or the
    reason it
    failed.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return _refine_loop(pr, p0, cfg)


def _refine_loop(pr: _Prepared, p0: np.ndarray, cfg: EllipseFitConfig
                 ) -> tuple[np.ndarray, float, np.ndarray] | str:
    n = pr.x.size
    ev = _Evaluator(pr.xy)
    p = [float(v) for v in p0]
    exact = cfg.max_joint_evaluations <= 0
    G, phi, fstep = ev.evaluate(p, None, exact=exact)
    n_eval = 1
    ssr = float(G[5, 5])
    if not math.isfinite(ssr):
        return "non-finite residuals at the direct fit"
    floor = (1e-13) ** 2 * n           # exact data: nothing left to gain
    lam = cfg.lm_lambda
    tol2 = cfg.step_tol ** 2
    prev_step2 = math.inf
    for _ in range(cfg.max_iter):
        if not exact and n_eval >= cfg.max_joint_evaluations:
            exact = True
            G, phi, fstep = ev.evaluate(p, phi, exact=True)
            ssr = float(G[5, 5])
            lam = max(lam, cfg.lm_lambda)
            prev_step2 = math.inf
        Gl = G.tolist()
        H = [row[:5] for row in Gl[:5]]
        g = [row[5] for row in Gl[:5]]
        feet_ok = fstep <= _FOOT_TOL
        if ssr <= floor and feet_ok:
            return np.array(p), ssr, G[:5, :5]
        sigma2 = ssr / (n - 5)
        while True:
            delta = _damped_step(H, g, lam)
            if delta is not None:
                step2 = _quad5(H, delta)
                q = [pi + di for pi, di in zip(p, delta)]
                if q[2] > 0.0 and q[3] > 0.0:
                    small = lam <= 1e-4 and (step2 <= tol2 * sigma2 or (
                        cfg.predict_stop and _predicted_small(step2, prev_step2,
                                                              tol2 * sigma2)))
                    if small and feet_ok:
                        return np.array(q), max(ssr - step2, 0.0), G[:5, :5]
                    if small or ssr <= floor:  # converged but for some feet: iterate them
                        q = p
                    G_new, phi_new, fstep_new = ev.evaluate(q, phi, exact=exact)
                    n_eval += 1
                    ssr_new = float(G_new[5, 5])
                    if math.isfinite(ssr_new) and (ssr_new <= ssr or q is p):
                        if q is not p:
                            prev_step2 = step2
                            lam = 0.0 if lam < 1e-5 else 0.1 * lam
                        break
                    if not feet_ok:    # no descent, but the feet at p were not exact yet:
                        q = p          # iterate them there before damping the step
                        G_new, phi_new, fstep_new = ev.evaluate(p, phi)
                        n_eval += 1
                        ssr_new = float(G_new[5, 5])
                        break
            lam = max(10.0 * lam, 1e-6)
            if lam > 1e8:              # no descent left: at the minimum to working precision
                if feet_ok:
                    return np.array(p), ssr, G[:5, :5]
                q, lam = p, 0.0
                G_new, phi_new, fstep_new = ev.evaluate(p, phi, exact=True)
                ssr_new = float(G_new[5, 5])
                break
        p, G, ssr, phi, fstep = q, G_new, ssr_new, phi_new, fstep_new
    return f"refinement did not converge in {cfg.max_iter} iterations"


# ================================================================================== public fits
def fit_ellipse_direct(points: np.ndarray, *, config: EllipseFitConfig | None = None,
                       exact: bool = False) -> EllipseFit | FitFailure:
    """Fitzgibbon's ellipse-specific direct least-squares fit (Halir–Flusser form).

    The points are centred on their mean and scaled to unit RMS radius before the fit, and
    the parameters scaled back, so centres far from the origin lose no precision.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Edge points (u, v), px (GUIDE §1).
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
        ``method="direct"`` (GUIDE §1 convention: a ≥ b, θ ∈ [0, π) from +u toward +v).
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
    likelihood, GUIDE §6). OpenCV's box is normalised at the boundary
    (:meth:`Ellipse.from_cv2_box`, GUIDE §1). `rms` and `cov` come from the first-order
    (Sampson) distances at that ellipse, as for :func:`fit_ellipse_direct`. Where OpenCV
    fails, returns no proper ellipse, or the covariance is undefined, the result is
    :func:`fit_ellipse_direct`'s (its guards name the reason); so also for collinear points
    (2×2 scatter). Fewer than five distinct points in general position (JᵀJ singular) are a
    :class:`FitFailure`.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Edge points (u, v), px (GUIDE §1).
    method : {"direct", "ams"}
    config : EllipseFitConfig, optional
        Guards' thresholds.

    Returns
    -------
    EllipseFit or FitFailure
        ``method`` is ``"direct"`` or ``"ams"`` (GUIDE §1: a ≥ b, θ ∈ [0, π) from +u toward
        +v).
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
        Edge points (u, v), px (GUIDE §1).
    method : {"refined", "direct"}
        ``"direct"`` returns :func:`fit_ellipse_direct` (first-order `rms` and `cov`).
    config : EllipseFitConfig, optional
        Iteration limits and guards.

    Returns
    -------
    EllipseFit or FitFailure
        Ellipse in GUIDE §1's convention (a ≥ b, θ ∈ [0, π) from +u toward +v). ``method`` is
        ``"refined"``, or ``"direct-fallback"`` if the refinement failed (logged).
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
    out = _refine(pr, p0 if start is None else start, cfg)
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
