"""Orthogonal-distance refinement and evaluation of many ellipses at once (pure numerics).

:func:`refine_ellipses` takes many point sets, each with a starting ellipse close to its
optimum (an algebraic fit of the same points), and refines them all together in one call of
the compiled refinement kernel :func:`coinvision.geometry.ellipse_refine._odr` (the one
:func:`coinvision.geometry.ellipse.fit_ellipse` uses too, there with Levenberg–Marquardt
damping): Gauss–Newton on the exact orthogonal distances, every point's foot on its ellipse
by the one foot-point solver. It minimises the same sum of squares as ``fit_ellipse``
(``method="refined"``) and reaches the same optimum, rms and covariance; a set where the
iteration does not converge (thin ellipses whose curvature radius b²/a is not large against
the residuals, starts far from the points) is handed to that fit, one at a time.
:func:`evaluate_ellipses` gives many algebraic fits their rms and covariance the same way,
without moving them.

Conventions (docs/conventions.md §1): (u, v) px; ellipses (cx, cy, a, b, θ) with
a ≥ b > 0, θ ∈ [0, π) from +u toward +v; the covariance is over those five parameters,
σ̂²·(JᵀJ)⁻¹ with σ̂² = SSR/(n − 5), θ's variance ``inf`` where θ is not determined (a circle).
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
    fit_ellipse,
    fit_ellipse_cv2,
)
from coinvision.geometry.ellipse_kernels import FAILED, OK, RULE_BATCH, _odr  # noqa: F401

_HALF_PI = 0.5 * math.pi
#: Most evaluations (Gauss–Newton steps and halvings) of a refinement before it is left to
#: ``fit_ellipse``.
_MAX_ITER = 12


def _theta_free(G: np.ndarray) -> np.ndarray:
    """Where θ is not determined (JᵀJ's θθ entry negligible: a circle), per Gram matrix."""
    diag = np.einsum("kii->ki", G[:, :4, :4])
    return G[:, 4, 4] <= 1e-14 * np.maximum(diag.max(axis=1), 1e-300)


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
    """All sets through the one refinement kernel (:func:`~coinvision.geometry.
    ellipse_kernels._odr`, ``RULE_BATCH``): Gauss–Newton on the sets to refine, a step that
    raises the sum of squares halved; the others only evaluated. A set whose residuals are not
    finite, whose step is not finite or whose axes turn non-positive, which has not
    converged in `max_iter` evaluations, or whose fit fails a guard (:func:`_finish_many`),
    is left to the fallback (``out`` None)."""
    counts = [len(p) for p in points]
    off = np.zeros(len(points) + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    pts = np.ascontiguousarray(np.concatenate(points), dtype=float)
    q0 = np.array([(s.cx, s.cy, s.a, s.b, s.theta) for s in starts], float)
    q, G, Hinv, status = _odr(pts, off, q0, refine.astype(np.int64), RULE_BATCH, 0.0,
                              float(cfg.step_tol), int(max(max_iter, 1)), False)
    done = np.flatnonzero(status == OK)
    cnt = np.array(counts)
    fits = _finish_many(q[done], G[done], Hinv[done], cnt[done], [points[j] for j in done],
                        [methods[j] for j in done], cfg)
    for j, f in zip(done.tolist(), fits):
        if f is not None:
            out[idx[j]] = f


def _finish_many(q: np.ndarray, G: np.ndarray, Hinv: np.ndarray, counts: np.ndarray,
                 points: list[np.ndarray], methods: list[str], cfg: EllipseFitConfig
                 ) -> list[EllipseFit | None]:
    """The EllipseFits at converged parameters (a ≥ b, θ ∈ [0, π)), the covariance
    σ̂²·(JᵀJ)⁻¹ from the kernel's (JᵀJ)⁻¹ (θ's variance inf where it is not determined);
    None where a guard fails (non-finite, non-positive axes, undefined covariance, absurd
    axes)."""
    if not len(q):
        return []
    n = counts.astype(float)
    ssr = np.maximum(G[:, 5, 5], 0.0)
    sigma2 = ssr / (n - 5)
    # θ is not determined for a circle: JᵀJ's θθ entry negligible, or (its JᵀJ taken one
    # step before) axes equal to 1e-7, the same measure (θθ ∝ (a − b)²); the kernel held it
    free = _theta_free(G) | (np.abs(q[:, 2] - q[:, 3]) <= 1e-7 * np.abs(q[:, 2:4]).max(axis=1))
    cov = (0.5 * sigma2)[:, None, None] * (Hinv + Hinv.transpose(0, 2, 1))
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
    # θ into [0, π) as Ellipse would (the rounding of the wrap to 0): then the results are in
    # the convention, checked above, and built without the constructors' checks
    q[q[:, 4] >= math.pi, 4] = 0.0
    rms = np.sqrt(ssr / n).tolist()
    par = q.tolist()
    nl = counts.tolist()
    out: list[EllipseFit | None] = []
    for i, good in enumerate(ok.tolist()):
        out.append(EllipseFit._trusted(Ellipse._trusted(*par[i]), rms[i], cov[i], nl[i],
                                       methods[i]) if good else None)
    return out
