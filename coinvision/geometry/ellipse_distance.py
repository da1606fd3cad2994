"""Orthogonal distances to an ellipse: the one foot-point kernel, Sampson distances, covariance.

:func:`_foot` is the one foot-point (nearest point on x²/a² + y²/b² = 1) solver of the
project, compiled (:func:`coinvision.jit.kernel`); :func:`_feet` runs it over many points,
each with its own ellipse (one ellipse: a and b repeated), and the refinement kernel of
:mod:`coinvision.geometry.ellipse_refine` calls it point by point. Also here: the first-order
(Sampson) distances and their Gram matrix, and the fits' covariance. Conventions:
``docs/conventions.md`` §1.
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.geometry.ellipse_model import (
    _FOOT_TOL,
    _HALF_PI,
)
from coinvision.jit import kernel

#: Most iterations of the foot solver (Newton, bisection where Newton leaves the bracket):
#: bisection alone halves the bracket [0, π/2] to 1e-15 rad in 51.
_FOOT_MAX_ITER = 64


@kernel(error_model="numpy")
def _foot_start(X: float, Y: float, a: float, b: float) -> float:
    """Starting foot angle in [0, π/2] for a point (X, Y) ≥ 0 on x²/a² + y²/b² = 1.

    The radial guess atan2(a Y, b X) (exact on the curve); near the major vertex (guess below
    0.8 rad, b < 0.4 a) the foot on the osculating parabola x = a − y²/(2R), R = b²/a,
    instead: the largest root of y³ + p y − q = 0, p = 2R (X − a + R), q = 2R² Y (Cardano, or
    the trigonometric form for three real roots inside the evolute's cusp), φ = arcsin(y/b) —
    where the radial guess leaves Newton's basin on thin ellipses. For b > a (inside an
    iteration) the on-axis solution near the cusp on the v axis, arcsin(b Y / (b² − a²)),
    caps the guess.
    """
    phi = math.atan2(a * Y, b * X)
    e2 = (a - b) * (a + b)
    if b < 0.4 * a:
        if phi < 0.8:
            R = b * b / a
            p = (X - (a - R)) * (2.0 * R)
            hq = 0.5 * (Y * (2.0 * R * R))
            p3 = p * (1.0 / 3.0)
            disc = hq * hq + p3 * p3 * p3
            if disc < 0.0:                      # three real roots (then p < 0)
                rr = math.sqrt(-p3)
                arg = min(max(hq / (rr * rr * rr), -1.0), 1.0)
                yc = 2.0 * rr * math.cos(math.acos(arg) * (1.0 / 3.0))
            else:
                sd = math.sqrt(disc)
                yc = np.cbrt(hq + sd) + np.cbrt(hq - sd)
            phi = math.asin(min(max(yc * (1.0 / b), 0.0), 1.0))
    elif e2 < 0.0:
        phi = min(phi, math.asin(min(b * Y / -e2, 1.0)))
    return phi


@kernel(error_model="numpy")
def _foot(X: float, Y: float, a: float, b: float, phi: float) -> tuple[float, float, float]:
    """The foot angle of a first-quadrant point (X, Y) ≥ 0 on x²/a² + y²/b² = 1 (a, b > 0).

    The nearest point (a cos φ, b sin φ) of a first-quadrant point lies in the first
    quadrant, φ ∈ [0, π/2], where it is the only root of g(φ) = b Y cos φ − (a X − e² cos φ)
    sin φ (e² = a² − b²; g = −D'(φ)/2 with D = ‖p − X(φ)‖²) for X, Y > 0 (Eberly), with
    g > 0 left of it. Newton's method on g from `phi` (a warm start; NaN or outside
    [0, π/2]: the cold start :func:`_foot_start`), safeguarded by a bracket narrowed by the
    sign of g at every iterate: where a Newton step leaves the bracket, or the iterate is no
    minimum of D (D'' ≤ 0), the bracket is bisected. It stops when a Newton step at a
    minimum is at most ``_FOOT_TOL`` rad; that step is applied to cos φ and sin φ to second
    order (error ≤ δ³/6), and Newton's quadratic convergence leaves the angle within ≈ K·δ²
    of the root (K = |g''/2g'|): the distance (stationary in φ) is exact to rounding. On the
    axes inside the evolute (Y = 0, a X < e²; X = 0, b Y < −e²) the foot is in closed form.

    Returns
    -------
    phi, cos_phi, sin_phi : float
        The first-quadrant foot angle, rad, and its cosine and sine (NaN for NaN input).
    """
    e2 = (a - b) * (a + b)
    ax = a * X
    by = b * Y
    if Y == 0.0 and ax < e2:                    # on the major axis inside the evolute
        c = ax / e2
        s = math.sqrt(max(1.0 - c * c, 0.0))
        return math.atan2(s, c), c, s
    if X == 0.0 and by < -e2:                   # (b > a) on the v axis inside the evolute
        s = by / -e2
        c = math.sqrt(max(1.0 - s * s, 0.0))
        return math.atan2(s, c), c, s
    if not (phi >= 0.0 and phi <= _HALF_PI):
        phi = _foot_start(X, Y, a, b)
    lo = 0.0
    hi = _HALF_PI
    for _ in range(_FOOT_MAX_ITER):
        c = math.cos(phi)
        s = math.sin(phi)
        m = ax - e2 * c
        g = by * c - s * m                      # > 0 left of the root
        h = s * (e2 * s + by) + c * m           # D''(φ)/2, > 0 at a minimum
        new = math.nan
        if h > 0.0:
            st = g / h
            if abs(st) <= _FOOT_TOL:
                w = 1.0 - 0.5 * st * st
                return phi + st, c * w - s * st, s * w + c * st
            new = phi + st
        if g < 0.0:
            hi = phi
        elif g > 0.0:
            lo = phi
        if not (new >= lo and new <= hi):
            new = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 or math.isnan(g):    # the bracket has closed (or NaN input)
            phi = new
            break
        phi = new
    return phi, math.cos(phi), math.sin(phi)


@kernel(error_model="numpy")
def _feet(xl: np.ndarray, yl: np.ndarray, a: np.ndarray, b: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest points (a cos φ, b sin φ) on x²/aᵢ² + y²/bᵢ² = 1 to the points (xlᵢ, ylᵢ),
    each in its ellipse's own frame (aᵢ, bᵢ > 0; one ellipse: a and b repeated): the signed
    cosine and sine of each foot's parametric angle (:func:`_foot` on the first-quadrant
    reflection (|xl|, |yl|), signs restored)."""
    n = xl.shape[0]
    c = np.empty(n)
    s = np.empty(n)
    for i in range(n):
        _, ci, si = _foot(abs(xl[i]), abs(yl[i]), a[i], b[i], math.nan)
        c[i] = math.copysign(ci, xl[i])
        s[i] = math.copysign(si, yl[i])
    return c, s


def _foot_local(xl: np.ndarray, yl: np.ndarray, a: float,
                b: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact nearest points (fx, fy) on x²/a² + y²/b² = 1 (a ≥ b ≥ 0), local frame."""
    xl = np.ascontiguousarray(xl, dtype=float)
    if b <= 0.0:
        fx = np.clip(xl, -a, a)
        return fx, np.zeros_like(fx)
    c, s = _feet(xl, np.ascontiguousarray(yl, dtype=float), np.full(xl.size, float(a)),
                 np.full(xl.size, float(b)))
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


