"""Orthogonal-distance refinement and evaluation of many ellipses at once (pure numerics).

:func:`refine_ellipses` takes many point sets, each with a starting ellipse close to its
optimum (an algebraic fit of the same points), and refines them all together: Gauss–Newton on
the exact orthogonal distances, every point's foot on its ellipse found by Newton's method,
all point sets concatenated so that each step costs a fixed number of numpy calls whatever
their number. It minimises the same sum of squares as :func:`coinvision.geometry.ellipse.
fit_ellipse` (``method="refined"``) and reaches the same optimum, rms and covariance; a set
where a foot or the iteration does not converge (points far from the ellipse, thin ellipses
whose curvature radius b²/a is not large against the residuals) is handed to that fit, one at
a time. :func:`evaluate_ellipses` gives many algebraic fits their rms and covariance the
same way, without moving them.

Conventions (docs/conventions.md §1): (u, v) px; ellipses (cx, cy, a, b, θ) with a ≥ b > 0, θ ∈ [0,
π)
from +u toward +v; the covariance is over those five parameters, σ̂²·(JᵀJ)⁻¹ with
σ̂² = SSR/(n − 5), θ's variance ``inf`` where θ is not determined (a circle).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from coinvision.geometry.ellipse import (
    DEFAULT_CONFIG,
    Ellipse,
    EllipseFit,
    EllipseFitConfig,
    FitFailure,
    _feet_exact,  # the core's safeguarded foot solver
    fit_ellipse,
    fit_ellipse_cv2,
)

_HALF_PI = 0.5 * math.pi
#: Newton steps on the feet per evaluation, and the largest last step (rad) that counts as
#: converged: that step is applied, and Newton's quadratic convergence leaves the angle within
#: ≈ K·step² ≈ 1e-12 rad (K = |g''/2g'| of order 1 away from the evolute's cusp); the
#: distances are stationary in the foot angle, hence exact to rounding.
_FOOT_ITER = 8
_FOOT_TOL = 1e-6
#: Most Gauss–Newton steps of a refinement before it is left to ``fit_ellipse``.
_MAX_ITER = 12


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
    if not ok.all():
        # points where plain Newton fails (inside the evolute near a thin ellipse's vertices):
        # their whole set's feet by the core's safeguarded solver (a, b are the set's own)
        for k in np.unique(seg[~ok]).tolist():
            lo = int(starts[k])
            hi = int(starts[k + 1]) if k + 1 < len(starts) else len(pts)
            ak, bk = float(q[k, 2]), float(q[k, 3])
            if not (ak > 0 and bk > 0) or bk > ak:
                continue
            phi[lo:hi], cf[lo:hi], sf[lo:hi] = _feet_exact(X[lo:hi], Y[lo:hi], ak, bk,
                                                           phi[lo:hi])
            ok[lo:hi] = np.isfinite(phi[lo:hi])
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


def _theta_free(G: np.ndarray) -> np.ndarray:
    """Where θ is not determined (JᵀJ's θθ entry negligible: a circle), per Gram matrix."""
    diag = np.einsum("kii->ki", G[:, :4, :4])
    return G[:, 4, 4] <= 1e-14 * np.maximum(diag.max(axis=1), 1e-300)


def _pin_theta(H: np.ndarray, free: np.ndarray) -> None:
    """Where θ is free (a circle), make JᵀJ (k, 5, 5) regular by fixing θ: its row and column
    zero, its diagonal 1 (in place)."""
    H[free, 4, :] = 0.0
    H[free, :, 4] = 0.0
    H[free, 4, 4] = 1.0


def _per_matrix(fn, H: np.ndarray, *args: np.ndarray) -> np.ndarray:
    """``fn(H, *args)`` over the stack; if a matrix is singular, matrix by matrix, NaN for
    the singular ones."""
    with np.errstate(all="ignore"):
        try:
            return fn(H, *args)
        except np.linalg.LinAlgError:
            out = None
            for i in range(len(H)):
                try:
                    r = fn(H[i], *(a[i] for a in args))
                except np.linalg.LinAlgError:
                    continue
                if out is None:
                    out = np.full((len(H), *np.shape(r)), np.nan)
                out[i] = r
            return out if out is not None else np.full(H.shape, np.nan)


def _step(G: np.ndarray) -> np.ndarray:
    """Gauss–Newton steps (k, 5) from the Gram matrices (θ kept where it is free)."""
    H = G[:, :5, :5].copy()
    g = G[:, :5, 5].copy()
    free = _theta_free(G)
    _pin_theta(H, free)
    g[free, 4] = 0.0
    return -_per_matrix(np.linalg.solve, H, g[:, :, None])[..., 0]


def refine_ellipses(points: Sequence[np.ndarray], starts: Sequence[Ellipse], *,
                    max_iter: int = _MAX_ITER,
                    config: EllipseFitConfig | None = None) -> list[EllipseFit | FitFailure]:
    """Refine many ellipse fits to their orthogonal-distance (maximum-likelihood) optimum.

    Parameters
    ----------
    points : sequence of numpy.ndarray, each (n_i, 2)
        Edge points (u, v), px (docs/conventions.md §1).
    starts : sequence of Ellipse
        A starting ellipse per set, near its optimum (e.g. ``cv2.fitEllipseAMS`` or the
        direct fit of the same points).
    max_iter : int
        Most Gauss–Newton steps; a set not converged by then is refined by
        :func:`~coinvision.geometry.ellipse.fit_ellipse` alone.
    config : EllipseFitConfig, optional
        Guards (``min_points``, ``max_axis_span``), the stopping rule (``step_tol``, see
        below) and the fallback's settings.

    Returns
    -------
    list of EllipseFit or FitFailure
        One per set, in order, ``method="refined"`` (or the fallback's result), a ≥ b and
        θ ∈ [0, π); ``rms`` the RMS distance, ``cov`` σ̂²·(JᵀJ)⁻¹.

    Notes
    -----
    Stopping rule: as :func:`~coinvision.geometry.ellipse.fit_ellipse`, a set has converged
    once the optimum is within ``step_tol`` standard errors, δᵀ·JᵀJ·δ ≤ tol²·σ̂², of the
    last iterate. Gauss–Newton on these residuals converges linearly at a rate ρ of about
    the residuals' size over the ellipse's least curvature radius, ρ ≈ rms·a/b²; the
    optimum then lies within ρ·‖δ‖ of the iterate after a step δ, so a step is the last one
    when δᵀ·JᵀJ·δ ≤ (tol/ρ)²·σ̂² (with ρ ≤ 0.1; otherwise the next step must be below tol
    itself); σ̂² and ρ are the linear model's after the step, from SSR − δᵀ·JᵀJ·δ. From an
    AMS start on sub-pixel edge points that is the first step. The sum of squares reported
    is then that linear model's, and JᵀJ the last evaluation's.
    """
    return _complete(points, starts, [True] * len(points), ["refined"] * len(points),
                     max_iter, config or DEFAULT_CONFIG)


def evaluate_ellipses(points: Sequence[np.ndarray], ellipses: Sequence[Ellipse], *,
                      method: Literal["direct", "ams"] = "direct",
                      config: EllipseFitConfig | None = None) -> list[EllipseFit | FitFailure]:
    """The EllipseFits of many algebraic fits: each ellipse's rms and covariance, all at once.

    Parameters
    ----------
    points : sequence of numpy.ndarray, each (n_i, 2)
        Edge points (u, v), px (docs/conventions.md §1).
    ellipses : sequence of Ellipse
        OpenCV's ``method`` fit (``cv2.fitEllipseDirect`` or ``cv2.fitEllipseAMS``) of each
        point set.
    method : {"direct", "ams"}
        Which fit the ellipses are (the results' ``method``, and the fall-back's).
    config : EllipseFitConfig, optional
        Guards.

    Returns
    -------
    list of EllipseFit or FitFailure
        One per set: the given ellipse with ``rms`` and ``cov`` = σ̂²·(JᵀJ)⁻¹ from the exact
        orthogonal distances at it (the refined fit's quantities, at the algebraic
        solution; to first order the Sampson ones of
        :func:`~coinvision.geometry.ellipse.fit_ellipse_cv2`). A set whose feet do not all
        converge, or whose covariance is undefined, gets ``fit_ellipse_cv2``'s result.
    """
    return _complete(points, ellipses, [False] * len(points), [method] * len(points), 0,
                     config or DEFAULT_CONFIG)


def complete_fits(points: Sequence[np.ndarray], ellipses: Sequence[Ellipse],
                  methods: Sequence[str], refine: Sequence[bool], *,
                  config: EllipseFitConfig | None = None) -> list[EllipseFit | FitFailure]:
    """:func:`refine_ellipses` for the sets with ``refine`` true, :func:`evaluate_ellipses`
    (``methods``: each set's algebraic fit, "direct" or "ams") for the others, in one pass.
    Where a refinement fails (:class:`FitFailure`), the set's algebraic fit is evaluated
    instead: the result is a refined fit where one exists, else the given one."""
    cfg = config or DEFAULT_CONFIG
    meth = [("refined" if r else m) for m, r in zip(methods, refine)]
    out = _complete(points, ellipses, list(refine), meth, _MAX_ITER, cfg)
    failed = [i for i, (r, f) in enumerate(zip(refine, out)) if r and not f]
    for method in {methods[i] for i in failed}:
        todo = [i for i in failed if methods[i] == method]
        for i, f in zip(todo, _complete([points[i] for i in todo], [ellipses[i] for i in todo],
                                        [False] * len(todo), [method] * len(todo), 0, cfg)):
            out[i] = f
    return out


def _fallback(points: np.ndarray, method: str, cfg: EllipseFitConfig
              ) -> EllipseFit | FitFailure:
    if method == "refined":
        return fit_ellipse(points, config=cfg)
    return fit_ellipse_cv2(points, method=method, config=cfg)  # type: ignore[arg-type]


def _complete(points: Sequence[np.ndarray], starts: Sequence[Ellipse], refine: list[bool],
              methods: list[str], max_iter: int, cfg: EllipseFitConfig
              ) -> list[EllipseFit | FitFailure]:
    k = len(points)
    if k != len(starts):
        raise ValueError("one start per point set is needed")
    out: list[EllipseFit | FitFailure | None] = [None] * k
    idx = [i for i in range(k) if len(points[i]) >= max(cfg.min_points, 6)
           and starts[i].b > 0]
    if idx:
        _batch([np.asarray(points[i], float) for i in idx], [starts[i] for i in idx],
               np.array([refine[i] for i in idx]), [methods[i] for i in idx], idx, out,
               max_iter, cfg)
    for i in range(k):
        if out[i] is None:
            out[i] = _fallback(points[i], methods[i], cfg)
    return out  # type: ignore[return-value]


def _batch(points: list[np.ndarray], starts: list[Ellipse], refine: np.ndarray,
           methods: list[str], idx: list[int], out: list, max_iter: int,
           cfg: EllipseFitConfig) -> None:
    """Gauss–Newton on the sets still iterating (the others drop out as they converge, and
    those not to refine after the first evaluation); a step that raises the sum of squares
    is halved; a set whose feet have not converged by the third evaluation, whose step is
    not finite, or whose axes turn non-positive, is left to the fallback (``out`` None)."""
    k = len(points)
    counts = np.array([len(p) for p in points])
    pts_all = np.concatenate(points)
    seg_all = np.repeat(np.arange(k), counts)
    phi_all = np.full(len(pts_all), np.nan)
    q = np.array([s.params for s in starts], float)
    state = np.zeros(k, np.int8)                 # 0 iterating, 1 converged, 2 fall back
    G_done = np.zeros((k, 6, 6))
    q_done = q.copy()
    ssr_prev = np.full(k, np.inf)
    q_prev = q.copy()
    last = np.zeros_like(q)
    for it in range(max(max_iter, 1)):
        live = np.flatnonzero(state == 0)
        if not live.size:
            break
        if it == 0:
            pts, seg, sel = pts_all, seg_all, None
            n_l = counts
        else:
            rank = np.full(k, -1)
            rank[live] = np.arange(live.size)
            sel = rank[seg_all] >= 0
            pts, seg = pts_all[sel], rank[seg_all[sel]]
            n_l = counts[live]
        first = np.concatenate(([0], np.cumsum(n_l)[:-1]))
        G, phi, feet_ok = _gram(pts, seg, first, q[live], None if sel is None else phi_all[sel])
        if sel is None:
            phi_all = phi
        else:
            phi_all[sel] = phi
        ssr = G[:, 5, 5]
        if it == 0:                               # the algebraic fits: done, or fall back
            keep = ~refine & feet_ok
            G_done[keep] = G[keep]
            state[keep] = 1
            state[~refine & ~feet_ok] = 2
            go = refine
            G, ssr, feet_ok, ok = G[go], ssr[go], feet_ok[go], live[go]
        else:
            worse = ~(ssr <= ssr_prev[live] * (1.0 + 1e-12) + 1e-300)
            if worse.any():                       # overshoot: back off to half the step
                w = live[worse]
                last[w] *= 0.5
                q[w] = q_prev[w] + last[w]
                state[w[np.abs(last[w]).max(axis=1) < 1e-12]] = 2
            ok = live[~worse]
            G, ssr, feet_ok = G[~worse], ssr[~worse], feet_ok[~worse]
        if not ok.size:
            continue
        delta = _step(G)
        step2 = np.einsum("ki,kij,kj->k", delta, G[:, :5, :5], delta)
        n_ok = counts[ok]
        ssr_lin = np.maximum(ssr - step2, 0.0)     # the linear model's, after the step
        sigma2 = ssr_lin / (n_ok - 5)
        tol2 = np.full(len(ok), cfg.step_tol ** 2)
        qa, qb = np.abs(q[ok, 2]), np.abs(q[ok, 3])
        rho = np.sqrt(ssr_lin / n_ok) * np.maximum(qa, qb) / np.minimum(qa, qb) ** 2
        fast = rho <= 0.1
        tol2[fast] /= np.maximum(rho[fast], 1e-300) ** 2
        now = feet_ok & (step2 <= tol2 * sigma2 + 1e-24 * n_ok)
        conv = ok[now]
        G_done[conv] = G[now]
        G_done[conv, 5, 5] = ssr_lin[now]
        q_done[conv] = q[conv] + delta[now]
        state[conv] = 1
        go = ~now & np.isfinite(step2) & (feet_ok | (it < 2))
        state[ok[~now & ~go]] = 2
        moving = ok[go]
        q_prev[moving], ssr_prev[moving], last[moving] = q[moving], ssr[go], delta[go]
        q[moving] = q[moving] + delta[go]
        state[moving[~((q[moving, 2] > 0) & (q[moving, 3] > 0))]] = 2
    done = np.flatnonzero(state == 1)
    fits = _finish_many(q_done[done], G_done[done], counts[done],
                        [points[j] for j in done], [methods[j] for j in done], cfg)
    for j, f in zip(done.tolist(), fits):
        out[idx[j]] = f


def _finish_many(q: np.ndarray, G: np.ndarray, counts: np.ndarray, points: list[np.ndarray],
                 methods: list[str], cfg: EllipseFitConfig) -> list[EllipseFit | None]:
    """The EllipseFits at converged parameters (a ≥ b, θ ∈ [0, π)); None where a guard fails
    (non-finite, non-positive axes, undefined covariance, absurd axes)."""
    if not len(q):
        return []
    n = counts.astype(float)
    ssr = np.maximum(G[:, 5, 5], 0.0)
    sigma2 = ssr / (n - 5)
    H = G[:, :5, :5].copy()
    # θ is not determined for a circle: JᵀJ's θθ entry negligible, or (its JᵀJ taken one
    # step before) axes equal to 1e-7, the same measure (θθ ∝ (a − b)²)
    free = _theta_free(G) | (np.abs(q[:, 2] - q[:, 3]) <= 1e-7 * np.abs(q[:, 2:4]).max(axis=1))
    _pin_theta(H, free)
    cov = _per_matrix(np.linalg.inv, H)
    cov = (0.5 * sigma2)[:, None, None] * (cov + cov.transpose(0, 2, 1))
    cov[free, 4, :] = 0.0
    cov[free, :, 4] = 0.0
    cov[free, 4, 4] = math.inf
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    allp = np.concatenate(points)
    span = np.hypot(*(np.maximum.reduceat(allp, first) - np.minimum.reduceat(allp, first)).T)
    ok = (np.isfinite(q).all(axis=1) & (q[:, 2] > 0) & (q[:, 3] > 0)
          & np.isfinite(cov[:, :4, :4]).all(axis=(1, 2))
          & (np.maximum(q[:, 2], q[:, 3]) <= cfg.max_axis_span * np.maximum(span, 1e-300)))
    swap = q[:, 3] > q[:, 2]                      # the same ellipse with a ≥ b
    if swap.any():
        perm = [0, 1, 3, 2, 4]
        cov[swap] = cov[swap][:, perm][:, :, perm]
        q = q.copy()
        q[swap, 2], q[swap, 3] = q[swap, 3], q[swap, 2].copy()
        q[swap, 4] += _HALF_PI
    q[:, 4] %= math.pi
    rms = np.sqrt(ssr / n)
    out: list[EllipseFit | None] = []
    for i, good in enumerate(ok.tolist()):
        if not good:
            out.append(None)
            continue
        cx, cy, a, b, th = q[i].tolist()
        out.append(EllipseFit(ellipse=Ellipse(cx, cy, a, b, th), rms=float(rms[i]), cov=cov[i],
                              n_points=int(counts[i]), method=methods[i]))
    return out
