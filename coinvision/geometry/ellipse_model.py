"""The ellipse types: :class:`Ellipse`, :class:`EllipseFit`, :class:`FitFailure` and the fits'
settings :class:`EllipseFitConfig`; conic coefficients → parameters.

Convention (``docs/conventions.md`` §1): pixel coordinates (u, v), u right, v down, origin at
the top-left pixel's centre; centre (cx, cy) in px; semi-axes a ≥ b > 0 in px; angle
θ ∈ [0, π) of the major axis, measured from +u toward +v (clockwise on screen). Every
constructor path goes through :func:`_normalised`, which swaps the axes when b > a and wraps θ
into [0, π). Import these names from :mod:`coinvision.geometry.ellipse`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

_TWO_PI = 2.0 * math.pi
_AMS_MAX_AXIS = 1e3     # normalised units (the points' RMS radius is 1): larger is no start
_HALF_PI = 0.5 * math.pi


def _normalised(cx: float, cy: float, a: float, b: float,
                theta: float) -> tuple[float, float, float, float, float]:
    """The one place where ellipse parameters are put into the convention of docs/conventions.md §1.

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


@dataclass(frozen=True, init=False)
class Ellipse:
    """An ellipse in image coordinates (docs/conventions.md §1).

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

    def __init__(self, cx: float, cy: float, a: float, b: float, theta: float) -> None:
        # written out (not the dataclass's __init__ and a __post_init__): a third of the cost,
        # and every fit builds ellipses; frozen, so the fields go into __dict__ directly
        cx, cy, a, b, theta = _normalised(cx, cy, a, b, theta)
        d = self.__dict__
        d["cx"] = cx
        d["cy"] = cy
        d["a"] = a
        d["b"] = b
        d["theta"] = theta

    @classmethod
    def _trusted(cls, cx: float, cy: float, a: float, b: float, theta: float) -> Ellipse:
        """The ellipse from Python floats already in the convention (finite, a ≥ b > 0,
        θ ∈ [0, π): the compiled fits' results, checked there), without the constructor's
        checks (a tenth of its cost: the batched fits build one per set)."""
        e = object.__new__(cls)
        e.__dict__.update(cx=cx, cy=cy, a=a, b=b, theta=theta)
        return e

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
            In the convention of docs/conventions.md §1.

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
        from coinvision.geometry.ellipse_distance import _foot_local  # (it imports this module)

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
        from coinvision.geometry.ellipse_distance import _foot_local  # (it imports this module)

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
        The fitted ellipse (docs/conventions.md §1 convention).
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

    @classmethod
    def _trusted(cls, ellipse: Ellipse, rms: float, cov: np.ndarray, n_points: int,
                 method: str) -> EllipseFit:
        """The fit from fields already checked (the batched fits: one per set), without the
        dataclass constructor's per-field cost."""
        f = object.__new__(cls)
        f.__dict__.update(ellipse=ellipse, rms=rms, cov=cov, n_points=n_points, method=method)
        return f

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


