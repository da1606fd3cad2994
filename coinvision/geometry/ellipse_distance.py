"""Orthogonal distances to an ellipse: foot points, residuals and their Jacobians.

The foot of a point on x²/a² + y²/b² = 1 (the ellipse's own frame) by safeguarded Newton
steps on the foot angle; the orthogonal residuals and their Jacobian over (cx, cy, a, b, θ);
the first-order (Sampson) distances and their Gram matrix; the fits' covariance. Used by the
fits in :mod:`coinvision.geometry.ellipse` (conventions: ``docs/conventions.md`` §1).
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.geometry.ellipse_model import (
    _FOOT_TOL,
    _FOOT_TOL_FAST,
    _HALF_PI,
)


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


