"""Orthogonal distances to an ellipse: foot points, Sampson distances, covariance.

The foot points come from the one compiled foot-point kernel
(:func:`coinvision.geometry.ellipse_kernels._foot`, over many points :func:`_feet`); here:
the nearest points in an ellipse's frame for :class:`~coinvision.geometry.ellipse.Ellipse`,
the first-order (Sampson) distances and their Gram matrix, and the fits' covariance.
Conventions: ``docs/conventions.md`` §1.
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.geometry.ellipse_kernels import _feet, _foot  # noqa: F401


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


