"""Orthogonal-distance refinement of many ellipses at once (pure numerics, vectorised).

:func:`refine_ellipses` takes many point sets, each with a starting ellipse close to its
optimum (an algebraic fit of the same points), and refines them all together: Gauss–Newton on
the exact orthogonal distances, every point's foot on its ellipse found by Newton's method,
all point sets concatenated so that each step costs a fixed number of numpy calls whatever
their number. It minimises the same sum of squares as :func:`coinvision.geometry.ellipse.
fit_ellipse` (``method="refined"``) and reaches the same optimum, rms and covariance; a set
where a foot or the iteration does not converge (points far from the ellipse, thin ellipses
whose curvature radius b²/a is not large against the residuals) is handed to that fit, one at
a time.

Conventions (GUIDE §1): (u, v) px; ellipses (cx, cy, a, b, θ) with a ≥ b > 0, θ ∈ [0, π)
from +u toward +v; the covariance is over those five parameters, σ̂²·(JᵀJ)⁻¹ with
σ̂² = SSR/(n − 5), θ's variance ``inf`` where θ is not determined (a circle).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from coinvision.geometry.ellipse import (
    DEFAULT_CONFIG,
    Ellipse,
    EllipseFit,
    EllipseFitConfig,
    FitFailure,
    fit_ellipse,
)

_HALF_PI = 0.5 * math.pi
#: Newton steps on the feet per evaluation, and the largest last step (rad) that counts as
#: converged (the distances are stationary in the foot angle: exact to ~1e-18 px then).
_FOOT_ITER = 8
_FOOT_TOL = 1e-9


def _feet(X: np.ndarray, Y: np.ndarray, a: np.ndarray, b: np.ndarray, phi: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """First-quadrant feet of (X, Y) ≥ 0 on ellipses (a, b) (per point), by Newton's method.

    Minimises D(φ) = (a cos φ − X)² + (b sin φ − Y)² over φ ∈ [0, π/2] from ``phi``.
    Returns (φ, cos φ, sin φ, converged): converged where the last step was at most
    ``_FOOT_TOL`` at a minimum (D'' > 0).
    """
    e2 = (a - b) * (a + b)
    ax, by = a * X, b * Y
    ok = np.zeros(X.shape, bool)
    live: np.ndarray | None = None               # after two sweeps: the unconverged only
    with np.errstate(divide="ignore", invalid="ignore"):
        for it in range(_FOOT_ITER):
            if live is None:
                p, e, u, w = phi, e2, ax, by
            else:
                p, e, u, w = phi[live], e2[live], ax[live], by[live]
            c, s = np.cos(p), np.sin(p)
            m = u - e * c                        # a X − e² cos φ
            g = w * c - s * m                    # −D'(φ)/2: > 0 left of the root
            h = s * (e * s + w) + c * m          # D''(φ)/2, > 0 at a minimum
            step = g / h
            conv = (np.abs(step) <= _FOOT_TOL) & (h > 0.0)
            p = np.clip(p + step, 0.0, _HALF_PI)
            if live is None:
                phi, ok = p, conv
            else:
                phi[live], ok[live] = p, conv
            if ok.all():
                break
            if it >= 1:
                live = np.flatnonzero(~ok)
    return phi, np.cos(phi), np.sin(phi), ok


def _gram(pts: np.ndarray, seg: np.ndarray, starts: np.ndarray, q: np.ndarray,
          phi: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per set: the 6×6 Gram matrix of [J | r] (JᵀJ, Jᵀr, SSR), the feet, feet converged.

    ``q`` (k, 5) parameters; ``seg`` each point's set; ``starts`` the sets' first indices.
    """
    qp = q[seg]
    th = qp[:, 4]
    c0, s0 = np.cos(th), np.sin(th)
    du = pts[:, 0] - qp[:, 0]
    dv = pts[:, 1] - qp[:, 1]
    xl = c0 * du + s0 * dv
    yl = c0 * dv - s0 * du
    a, b = qp[:, 2], qp[:, 3]
    X, Y = np.abs(xl), np.abs(yl)
    if phi is None:
        phi = np.arctan2(a * Y, b * X)
    phi, cf, sf, ok = _feet(X, Y, a, b, phi)
    cf = np.copysign(cf, xl)
    sf = np.copysign(sf, yl)
    nx, ny = b * cf, a * sf                      # outward normal at the foot (unnormalised)
    nn = np.hypot(nx, ny)
    nx /= nn
    ny /= nn
    A = np.empty((len(pts), 6))
    A[:, 5] = nx * (xl - a * cf) + ny * (yl - b * sf)   # signed distance, > 0 outside
    A[:, 0] = s0 * ny - c0 * nx                  # ∂r/∂cx
    A[:, 1] = -(s0 * nx + c0 * ny)               # ∂r/∂cy
    A[:, 2] = -nx * cf                           # ∂r/∂a
    A[:, 3] = -ny * sf                           # ∂r/∂b
    A[:, 4] = nx * yl - ny * xl                  # ∂r/∂θ
    ends = [*starts[1:].tolist(), len(pts)]
    G = np.stack([A[s:e].T @ A[s:e] for s, e in zip(starts.tolist(), ends)])
    set_ok = np.logical_and.reduceat(ok, starts)
    return G, phi, set_ok


def _step(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Newton steps (k, 5) from the Gram matrices, and where θ is not determined."""
    H = G[:, :5, :5].copy()
    g = G[:, :5, 5].copy()
    diag = np.einsum("kii->ki", H)
    free_theta = H[:, 4, 4] <= 1e-14 * np.maximum(diag[:, :4].max(axis=1), 1e-300)
    if free_theta.any():                          # a circle: θ is arbitrary, keep it
        H[free_theta, 4, :] = 0.0
        H[free_theta, :, 4] = 0.0
        H[free_theta, 4, 4] = 1.0
        g[free_theta, 4] = 0.0
    with np.errstate(all="ignore"):
        try:
            delta = -np.linalg.solve(H, g[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            delta = np.full(g.shape, np.nan)
            for i in range(len(H)):
                try:
                    delta[i] = -np.linalg.solve(H[i], g[i])
                except np.linalg.LinAlgError:
                    pass
    return delta, free_theta


def refine_ellipses(points: Sequence[np.ndarray], starts: Sequence[Ellipse], *,
                    max_iter: int = 12,
                    config: EllipseFitConfig | None = None) -> list[EllipseFit | FitFailure]:
    """Refine many ellipse fits to their orthogonal-distance (maximum-likelihood) optimum.

    Parameters
    ----------
    points : sequence of numpy.ndarray, each (n_i, 2)
        Edge points (u, v), px (GUIDE §1), n_i ≥ ``config.min_points``.
    starts : sequence of Ellipse
        A starting ellipse per set, near its optimum (e.g. ``cv2.fitEllipseAMS`` or the
        direct fit of the same points).
    max_iter : int
        Most Gauss–Newton steps; a set not converged by then is refined by
        :func:`~coinvision.geometry.ellipse.fit_ellipse` alone.
    config : EllipseFitConfig, optional
        Guards (``min_points``, ``max_axis_span``), the stopping rule (``step_tol``: a set has
        converged when its step δ is below that many standard errors, δᵀ·JᵀJ·δ ≤ tol²·σ̂²,
        as in :func:`~coinvision.geometry.ellipse.fit_ellipse`) and the fallback's settings.

    Returns
    -------
    list of EllipseFit or FitFailure
        One per set, in order, ``method="refined"`` (or the fallback's result), a ≥ b and
        θ ∈ [0, π); ``rms`` the exact RMS distance, ``cov`` σ̂²·(JᵀJ)⁻¹.
    """
    cfg = config or DEFAULT_CONFIG
    k = len(points)
    if k != len(starts):
        raise ValueError("one start per point set is needed")
    out: list[EllipseFit | FitFailure | None] = [None] * k
    idx = [i for i in range(k) if len(points[i]) >= cfg.min_points and starts[i].b > 0]
    for i in set(range(k)) - set(idx):
        out[i] = fit_ellipse(points[i], config=cfg)
    if idx:
        _refine_batch([points[i] for i in idx], [starts[i] for i in idx], idx, out,
                      max_iter, cfg)
    return out  # type: ignore[return-value]


def _refine_batch(points: list[np.ndarray], starts: list[Ellipse], idx: list[int],
                  out: list, max_iter: int, cfg: EllipseFitConfig) -> None:
    counts = np.array([len(p) for p in points])
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    pts = np.concatenate([np.asarray(p, float) for p in points])
    seg = np.repeat(np.arange(len(points)), counts)
    q = np.array([s.params for s in starts], float)
    phi = None
    done = np.zeros(len(points), bool)
    failed = np.zeros(len(points), bool)
    G_done = np.zeros((len(points), 6, 6))
    q_done = q.copy()
    free_done = np.zeros(len(points), bool)
    ssr_prev = np.full(len(points), np.inf)
    q_prev = q.copy()
    last = np.zeros_like(q)
    for _ in range(max_iter):
        G, phi, feet_ok = _gram(pts, seg, first, q, phi)
        ssr = G[:, 5, 5]
        worse = ~(ssr <= ssr_prev * (1.0 + 1e-12) + 1e-300) & ~done
        if worse.any():                           # overshoot: back off to half the step
            last[worse] *= 0.5
            q[worse] = q_prev[worse] + last[worse]
            failed |= worse & (np.abs(last).max(axis=1) < 1e-12)
            continue
        delta, free = _step(G)
        step2 = np.einsum("ki,kij,kj->k", delta, G[:, :5, :5], delta)
        small = step2 <= (cfg.step_tol ** 2 / (counts - 5)) * ssr + 1e-24 * counts
        now = ~done & feet_ok & small
        G_done[now], q_done[now], free_done[now] = G[now], q[now] + delta[now], free[now]
        done |= now
        failed |= ~np.isfinite(step2) & ~done
        if (done | failed).all():
            break
        q_prev, ssr_prev, last = q.copy(), ssr.copy(), delta
        live = ~done & ~failed
        q[live] = q[live] + delta[live]
        failed |= live & ~((q[:, 2] > 0) & (q[:, 3] > 0))
    for j, i in enumerate(idx):
        if done[j] and not failed[j]:
            fit = _finish(q_done[j], G_done[j], bool(free_done[j]), int(counts[j]),
                          points[j], cfg)
            if fit is not None:
                out[i] = fit
                continue
        out[i] = fit_ellipse(points[j], config=cfg)


def _finish(p: np.ndarray, G: np.ndarray, free_theta: bool, n: int, pts: np.ndarray,
            cfg: EllipseFitConfig) -> EllipseFit | None:
    """The EllipseFit at the converged parameters (a ≥ b, θ ∈ [0, π)), or None if unguarded."""
    if not (np.isfinite(p).all() and p[2] > 0 and p[3] > 0 and n > 5):
        return None
    H = G[:5, :5]
    ssr = max(float(G[5, 5]), 0.0)
    sigma2 = ssr / (n - 5)
    try:
        if free_theta:
            cov = np.zeros((5, 5))
            cov[:4, :4] = sigma2 * np.linalg.inv(H[:4, :4])
            cov[4, 4] = math.inf
        else:
            cov = np.linalg.inv(H)
            cov = 0.5 * sigma2 * (cov + cov.T)
    except np.linalg.LinAlgError:
        return None
    if not np.isfinite(cov[:4, :4]).all():
        return None
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = math.hypot(*(hi - lo))
    if max(p[2], p[3]) > cfg.max_axis_span * max(span, 1e-300):
        return None
    cx, cy, a, b, th = (float(v) for v in p)
    if b > a:                                     # the same ellipse with a ≥ b
        perm = [0, 1, 3, 2, 4]
        cov = cov[np.ix_(perm, perm)]
        a, b, th = b, a, th + _HALF_PI
    return EllipseFit(ellipse=Ellipse(cx, cy, a, b, th % math.pi),
                      rms=math.sqrt(ssr / n), cov=cov, n_points=n, method="refined")
