"""The refinement of an ellipse fit toward the orthogonal-distance (maximum-likelihood)
optimum: a damped Gauss–Newton (Levenberg–Marquardt) iteration over (cx, cy, a, b, θ) with the
exact foot points of :mod:`coinvision.geometry.ellipse_distance`.

Private to :mod:`coinvision.geometry.ellipse` (:func:`~coinvision.geometry.ellipse.fit_ellipse`).
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.geometry.ellipse_algebraic import (
    _Prepared,
)
from coinvision.geometry.ellipse_distance import (
    _feet_exact,
    _foot_start,
)
from coinvision.geometry.ellipse_model import (
    _FOOT_TOL,
    _HALF_PI,
    EllipseFitConfig,
)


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


