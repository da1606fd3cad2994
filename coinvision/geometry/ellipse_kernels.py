"""The compiled ellipse kernels: the one foot-point solver and the one orthogonal-distance
refinement (``docs/conventions.md`` §1).

- :func:`_foot`: the nearest point of x²/a² + y²/b² = 1 to a point, in the ellipse's frame;
  :func:`_feet` runs it over many points, each with its own ellipse (one ellipse: a and b
  repeated). Every foot point of the project comes from it: the distances of
  :class:`~coinvision.geometry.ellipse.Ellipse`, and the refinement below.
- :func:`_odr`: the orthogonal-distance (maximum-likelihood) refinement, or only the
  evaluation, of many point sets at once — each set a slice of one (N, 2) point array given
  by segment offsets, with its own starting ellipse — by Gauss–Newton / Levenberg–Marquardt
  over (cx, cy, a, b, θ), every point's foot by :func:`_foot` warm-started from the previous
  evaluation's. One fit is the batch with one set. Per set it returns the parameters, the
  6×6 Gram matrix of [J | r] (JᵀJ, Jᵀr, the sum of squares) from which the callers take the
  rms and the covariance, and a status.

Two step-control rules, chosen per call, let it serve both of its callers with the results
they had before it was compiled:

- ``RULE_BATCH`` (:mod:`coinvision.geometry.ellipse_batch`: the measurement's many fits from
  AMS starts): plain Gauss–Newton; a step that raises the sum of squares is halved; the stop
  is scaled by the observed convergence rate (see
  :func:`~coinvision.geometry.ellipse_batch.refine_ellipses`); θ is held where it is not
  determined (a circle); at most `max_iter` evaluations.
- ``RULE_LM`` (:func:`coinvision.geometry.ellipse.fit_ellipse`, on normalised coordinates):
  Levenberg–Marquardt, the damping λ (relative to diag JᵀJ) falling tenfold per accepted step
  (to 0 below 1e-5) and growing tenfold on a rejected one; a step counts as the last once
  λ ≤ 1e-4 and δᵀ·JᵀJ·δ ≤ tol²·σ̂²; at most `max_iter` accepted steps.

Both apply the last step with the linear model's sum of squares SSR − δᵀ·JᵀJ·δ and JᵀJ of the
last evaluation. The 5×5 solves are a Cholesky factorisation written out in the kernel (no
LAPACK call is reachable from inside a compiled loop without numba's SciPy bindings, and at
5×5 it is a few dozen flops); it is tested against ``numpy.linalg.solve``.

All of them live in this one module on purpose: numba's on-disk cache of a kernel is keyed by
its own source file only, so a kernel calling a kernel of another module could keep stale
machine code after an edit of that module. Every kernel is compiled with
:func:`coinvision.jit.kernel` (``error_model="numpy"``: a division by zero gives inf or NaN, as
in numpy, rather than raising; the guards test for them).
"""

from __future__ import annotations

import math

import numpy as np

from coinvision.jit import kernel

_HALF_PI = 0.5 * math.pi
#: rad: a foot angle's last Newton step below this leaves the foot exact to rounding.
_FOOT_TOL = 1e-8
#: Most iterations of the foot solver (Newton, bisection where Newton leaves the bracket):
#: bisection alone halves the bracket [0, π/2] to 1e-15 rad in 51.
_FOOT_MAX_ITER = 64


# Long by design (about 110 lines): the bracketed Newton, its start and the rotation of
# (cos, sin) through the steps stay inline in one compiled function (see _odr).
@kernel(error_model="numpy")
def _foot(X: float, Y: float, a: float, b: float, phi: float) -> tuple[float, float, float]:
    """The foot angle of a first-quadrant point (X, Y) ≥ 0 on x²/a² + y²/b² = 1 (a, b > 0).

    The nearest point (a cos φ, b sin φ) of a first-quadrant point lies in the first
    quadrant, φ ∈ [0, π/2], where it is the only root of g(φ) = b Y cos φ − (a X − e² cos φ)
    sin φ (e² = a² − b²; g = −D'(φ)/2 with D = ‖p − X(φ)‖²) for X, Y > 0 (Eberly), with
    g > 0 left of it. Newton's method on g from `phi` (a warm start; NaN or outside
    [0, π/2]: the cold start below), its cosine and sine carried along by
    rotating them through each step (a Taylor series exact to rounding for steps up to
    0.1 rad; larger steps call cos and sin), safeguarded by a bracket narrowed by the sign of
    g at every iterate: where a Newton step leaves the bracket, or the iterate is no minimum
    of D (D'' ≤ 0), the bracket is bisected. It stops when a Newton step at a minimum is at
    most ``_FOOT_TOL`` rad; that step is applied to cos φ and sin φ to second order (error
    ≤ δ³/6), and Newton's quadratic convergence leaves the angle within ≈ K·δ² of the root
    (K = |g''/2g'|): the distance (stationary in φ) is exact to rounding. On the axes inside
    the evolute (Y = 0, a X < e²; X = 0, b Y < −e²) the foot is in closed form.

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
        # the cold start: the radial guess atan2(a Y, b X) (exact on the curve); near the
        # major vertex (guess below 0.8 rad, tan 0.8 = 1.0296…, b < 0.4 a) the foot on the
        # osculating parabola x = a − y²/(2R), R = b²/a, instead: the largest root of
        # y³ + p y − q = 0, p = 2R (X − a + R), q = 2R² Y (Cardano, or the trigonometric
        # form for three real roots inside the evolute's cusp), φ = arcsin(y/b) — where the
        # radial guess leaves Newton's basin on thin ellipses; for b > a (inside an
        # iteration) the on-axis solution near the cusp on the v axis, arcsin(bY/(b² − a²)),
        # caps the guess. The angle as atan2(w, u) of a direction (u, w) ≥ 0, to ~2e-6 rad
        # (a start: an odd minimax polynomial on [0, 1] reflected about π/4, a fifth of
        # libm's atan2 cost)
        u = b * X
        w = a * Y
        if b < 0.4 * a:
            if w < 1.0296385570503641 * u:
                R = b * b / a
                p = (X - (a - R)) * (2.0 * R)
                hq = 0.5 * (Y * (2.0 * R * R))
                p3 = p * (1.0 / 3.0)
                disc = hq * hq + p3 * p3 * p3
                if disc < 0.0:                  # three real roots (then p < 0)
                    rr = math.sqrt(-p3)
                    arg = min(max(hq / (rr * rr * rr), -1.0), 1.0)
                    yc = 2.0 * rr * math.cos(math.acos(arg) * (1.0 / 3.0))
                else:
                    sd = math.sqrt(disc)
                    yc = np.cbrt(hq + sd) + np.cbrt(hq - sd)
                w = min(max(yc * (1.0 / b), 0.0), 1.0)
                u = math.sqrt(1.0 - w * w)
        elif e2 < 0.0:
            sv = min(by / -e2, 1.0)
            cv = math.sqrt(1.0 - sv * sv)
            if sv * u < w * cv:
                w = sv
                u = cv
        if not (u > 0.0 or w > 0.0):            # the centre: a foot on the minor axis
            phi = _HALF_PI
        else:
            z = w / u if w <= u else u / w
            z2 = z * z
            t = z * (0.99997726 + z2 * (-0.33262347 + z2 * (0.19354346 + z2 * (
                -0.11643287 + z2 * (0.05265332 - 0.01172120 * z2)))))
            phi = t if w <= u else _HALF_PI - t
    c = math.cos(phi)
    s = math.sin(phi)
    lo = 0.0
    hi = _HALF_PI
    for _ in range(_FOOT_MAX_ITER):
        m = ax - e2 * c
        g = by * c - s * m                      # > 0 left of the root
        h = s * (e2 * s + by) + c * m           # D''(φ)/2, > 0 at a minimum
        new = math.nan
        st = 0.0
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
        if not (new >= lo and new <= hi):       # bisect
            new = 0.5 * (lo + hi)
            st = new - phi
        if hi - lo <= 1e-15 or math.isnan(g):   # the bracket has closed (or NaN input)
            phi = new
            break
        phi = new
        if abs(st) <= 0.1:                      # rotate (c, s) by st
            t2 = st * st
            cd = 1.0 - t2 * (0.5 - t2 * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 * (1.0 / 40320.0))))
            sd = st * (1.0 - t2 * (1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 * (
                1.0 / 5040.0 - t2 * (1.0 / 362880.0)))))
            c, s = c * cd - s * sd, s * cd + c * sd
        else:
            c = math.cos(phi)
            s = math.sin(phi)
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


#: Step-control rules of :func:`_odr`.
RULE_BATCH = 0
RULE_LM = 1

#: Statuses of :func:`_odr` per set.
OK = 0                   # refined (or evaluated) to the rule's stop
NOT_FINITE = 1           # non-finite residuals at the start
NOT_CONVERGED = 2        # no stop within max_iter (or the step vanished, RULE_BATCH)
FAILED = 3               # a non-finite step, non-positive axes (RULE_BATCH)


@kernel(error_model="numpy")
def _gram(pts: np.ndarray, lo: int, hi: int, q: np.ndarray, phi: np.ndarray,
          G: np.ndarray, acc: np.ndarray, row: np.ndarray) -> None:
    """G = AᵀA (6×6, in place) for A = [J | r] of points ``pts[lo:hi]`` at ellipse
    q = (cx, cy, a, b, θ): the signed orthogonal distances r (> 0 outside) and their
    Jacobian ∂r/∂q = −n·∂X/∂q at the (fixed) foot X, n the outward unit normal there.
    ``phi[lo:hi]``: the first-quadrant foot angles, warm start in (NaN: cold), out.
    ``acc`` (21,) and ``row`` (6,): work arrays."""
    cx, cy, a, b, th = q[0], q[1], q[2], q[3], q[4]
    c0 = math.cos(th)
    s0 = math.sin(th)
    for i in range(21):
        acc[i] = 0.0
    for i in range(lo, hi):
        du = pts[i, 0] - cx
        dv = pts[i, 1] - cy
        xl = c0 * du + s0 * dv
        yl = c0 * dv - s0 * du
        ph, cf, sf = _foot(abs(xl), abs(yl), a, b, phi[i])
        phi[i] = ph
        cf = math.copysign(cf, xl)
        sf = math.copysign(sf, yl)
        nx = b * cf                             # outward normal at the foot (unnormalised)
        ny = a * sf
        nn = math.hypot(nx, ny)
        nx /= nn
        ny /= nn
        row[0] = s0 * ny - c0 * nx              # ∂r/∂cx
        row[1] = -(s0 * nx + c0 * ny)           # ∂r/∂cy
        row[2] = -nx * cf                       # ∂r/∂a
        row[3] = -ny * sf                       # ∂r/∂b
        row[4] = nx * yl - ny * xl              # ∂r/∂θ
        row[5] = nx * (xl - a * cf) + ny * (yl - b * sf)
        k = 0
        for u in range(6):
            ru = row[u]
            for v in range(u, 6):
                acc[k] += ru * row[v]
                k += 1
    k = 0
    for u in range(6):
        for v in range(u, 6):
            G[u, v] = acc[k]
            G[v, u] = acc[k]
            k += 1


@kernel(error_model="numpy")
def _solve(G: np.ndarray, lam: float, pin: bool, out: np.ndarray, W: np.ndarray) -> bool:
    """δ = −(H + λ·D)⁻¹·g (in ``out``) for H = G[:5, :5], g = G[:5, 5], D = diag(H) floored
    at 1e-12·trace(H) (λ > 0 only); with `pin`, θ is held (its row and column of H zero, its
    diagonal 1, g's entry 0). Cholesky in place in the work array ``W`` (5, 7); False if
    H + λ·D is not (numerically) positive definite or the step is not finite."""
    m = out.shape[0]                            # (= 5; a run-time bound: no unrolling)
    for i in range(m):
        for j in range(m):
            W[i, j] = G[i, j]
        W[i, m] = -G[i, 5]
    if pin:
        for i in range(m):
            W[m - 1, i] = 0.0
            W[i, m - 1] = 0.0
        W[m - 1, m - 1] = 1.0
        W[m - 1, m] = 0.0
    if lam > 0.0:
        fl = 0.0
        for i in range(m):
            fl += W[i, i]
        fl *= 1e-12
        for i in range(m):
            W[i, i] += lam * max(W[i, i], fl)
    for j in range(m):                          # L in the lower triangle
        s = W[j, j]
        for k in range(j):
            s -= W[j, k] * W[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        W[j, j] = d
        for i in range(j + 1, m):
            t = W[i, j]
            for k in range(j):
                t -= W[i, k] * W[j, k]
            W[i, j] = t / d
    for i in range(m):                          # L z = rhs (z in column m + 1)
        t = W[i, m]
        for k in range(i):
            t -= W[i, k] * W[k, m + 1]
        W[i, m + 1] = t / W[i, i]
    for i in range(m - 1, -1, -1):              # Lᵀ out = z
        t = W[i, m + 1]
        for k in range(i + 1, m):
            t -= W[k, i] * out[k]
        out[i] = t / W[i, i]
    for i in range(m):
        if not math.isfinite(out[i]):
            return False
    return True


def _odr(pts: np.ndarray, off: np.ndarray, q0: np.ndarray, refine: np.ndarray, rule: int,
         lam0: float, step_tol: float, max_iter: int, predict_stop: bool
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Orthogonal-distance refinement (or evaluation) of many point sets; see the module.

    The outputs and the work arrays are allocated here, in numpy, and filled by the kernel
    :func:`_odr_into`: a kernel that allocates no array compiles markedly faster (numba
    compiles each array constructor it calls, and the kernel's own code around them).

    Parameters
    ----------
    pts : numpy.ndarray, (N, 2)
        All sets' points, set j being ``pts[off[j]:off[j + 1]]``.
    off : numpy.ndarray of int64, (k + 1,)
        Segment offsets.
    q0 : numpy.ndarray, (k, 5)
        Starting ellipses (cx, cy, a, b, θ), same units as `pts`.
    refine : numpy.ndarray of int64, (k,)
        0: only evaluate at the start; else refine.
    rule : int
        ``RULE_BATCH`` or ``RULE_LM`` (the module's text).
    lam0 : float
        The first damping (``RULE_LM``).
    step_tol : float
        The stop: a step below this many standard errors (scaled, ``RULE_BATCH``).
    max_iter : int
        Most evaluations (``RULE_BATCH``) or accepted steps (``RULE_LM``).
    predict_stop : bool
        ``RULE_LM``: also stop when the steps still to come, predicted for linear
        convergence at the observed rate ρ = √(δᵀHδ / previous δᵀHδ) ≤ 0.3, are below the
        tolerance: the distance left after this step, ρ/(1 − ρ) times this step.

    Returns
    -------
    q, G, Hinv, status : numpy.ndarray
        (k, 5) parameters (axes possibly unordered), (k, 6, 6) Gram matrices of [J | r]
        (G[5, 5] the linear model's SSR after the last step), (k, 5, 5) (JᵀJ)⁻¹ (the
        covariance over σ̂²; where θ is not determined — JᵀJ's θθ entry negligible, or the
        axes equal to 1e-7, the same measure, θθ ∝ (a − b)² — θ held and its column 0; NaN
        where JᵀJ is not positive definite or the set not ``OK``), (k,) statuses (``OK`` …).
    """
    # one specialisation: float64 / int64, C-contiguous (no copy where they are already)
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    off = np.ascontiguousarray(off, dtype=np.int64)
    q0 = np.ascontiguousarray(q0, dtype=np.float64)
    refine = np.ascontiguousarray(refine, dtype=np.int64)
    k = q0.shape[0]
    q_out = q0.copy()
    G_out = np.zeros((k, 6, 6))
    Hinv = np.full((k, 5, 5), np.nan)
    status = np.zeros(k, np.int64)
    phi = np.full(pts.shape[0], np.nan)
    work = np.empty((2, 6, 6))                   # G at the current iterate, at the candidate
    vec = np.empty((4, 5))                       # p, q, d, the last step
    _odr_into(pts, off, q0, refine, rule, lam0, step_tol, max_iter, predict_stop,
              q_out, G_out, Hinv, status, phi, work[0], work[1], vec[0], vec[1], vec[2],
              vec[3], np.empty((5, 7)), np.empty(21), np.empty(6))
    return q_out, G_out, Hinv, status


# Long by design (about 200 lines): one loop holds both step rules with one evaluation and
# one solve site, because each extra compiled function costs compilation on a fresh install
# and numba's cache is keyed by file (docs/architecture.md, "Compiled kernels"). It
# allocates nothing (its caller does: faster to compile).
@kernel(error_model="numpy")
def _odr_into(pts: np.ndarray, off: np.ndarray, q0: np.ndarray, refine: np.ndarray,
              rule: int, lam0: float, step_tol: float, max_iter: int, predict_stop: bool,
              q_out: np.ndarray, G_out: np.ndarray, Hinv: np.ndarray, status: np.ndarray,
              phi: np.ndarray, G: np.ndarray, Gn: np.ndarray, p: np.ndarray, q: np.ndarray,
              d: np.ndarray, last: np.ndarray, W: np.ndarray, acc: np.ndarray,
              row: np.ndarray) -> None:
    """:func:`_odr` into its outputs (``q_out`` = q0, ``G_out`` = 0, ``Hinv`` = NaN,
    ``status``, ``phi`` = NaN as given) with the work arrays G, Gn (6, 6), p, q, d, last
    (5,), W (5, 7), acc (21,), row (6,)."""
    k = q0.shape[0]
    tol2 = step_tol * step_tol
    lm = rule == RULE_LM
    for j in range(k):
        lo = off[j]
        hi = off[j + 1]
        n = hi - lo
        for i in range(5):
            q[i] = q0[j, i]
        st = OK
        lam = lam0 if lm else 0.0
        prev_step2 = math.inf
        step2 = 0.0
        ssr = math.inf
        n_eval = 0
        n_acc = 0
        floor = (1e-13) ** 2 * n                 # exact data: nothing left to gain
        while True:
            # ---- evaluate the candidate q (the start first): the one evaluation site
            _gram(pts, lo, hi, q, phi, Gn, acc, row)
            n_eval += 1
            take = n_eval == 1
            if n_eval == 1:
                if not math.isfinite(Gn[5, 5]):
                    st = NOT_FINITE
                if refine[j] == 0 or st != OK:
                    for i in range(5):
                        p[i] = q[i]
                    for u in range(6):
                        for v in range(6):
                            G[u, v] = Gn[u, v]
                    break
            elif not lm:                         # descent, else halve the step
                if Gn[5, 5] <= ssr * (1.0 + 1e-12) + 1e-300:
                    take = True
                else:
                    big = 0.0
                    for i in range(5):
                        last[i] *= 0.5
                        q[i] = p[i] + last[i]
                        big = max(big, abs(last[i]))
                    if big < 1e-12 or n_eval >= max_iter:
                        st = NOT_CONVERGED
                        break
                    continue
            elif math.isfinite(Gn[5, 5]) and Gn[5, 5] <= ssr:
                prev_step2 = step2
                lam = 0.0 if lam < 1e-5 else 0.1 * lam
                take = True
            else:
                lam = max(10.0 * lam, 1e-6)
            if take:                             # q is the new iterate
                for i in range(5):
                    p[i] = q[i]
                for u in range(6):
                    for v in range(6):
                        G[u, v] = Gn[u, v]
                ssr = G[5, 5]
                if n_eval > 1:
                    n_acc += 1
                if lm and n_acc >= max_iter:
                    st = NOT_CONVERGED
                    break
                if lm and ssr <= floor:
                    break
            elif lam > 1e8:            # no descent left: at the minimum to working precision
                break
            # ---- steps from p until a candidate to evaluate (or the stop)
            stop = False
            while True:
                # θ held where not determined (RULE_BATCH): JᵀJ's θθ entry negligible
                free = (not lm) and G[4, 4] <= 1e-14 * max(G[0, 0], G[1, 1], G[2, 2],
                                                            G[3, 3], 1e-300)
                solved = _solve(G, lam, free, d, W)   # the one solve site
                step2 = 0.0                      # δᵀ·JᵀJ·δ
                if solved:
                    for u in range(5):
                        r = 0.0
                        for v in range(5):
                            r += G[u, v] * d[v]
                        step2 += d[u] * r
                for i in range(5):
                    q[i] = p[i] + d[i]
                    last[i] = d[i]
                positive = q[2] > 0.0 and q[3] > 0.0
                if not lm:
                    if not solved:
                        st = FAILED
                        stop = True
                        break
                    ssr_lin = max(ssr - step2, 0.0)   # the linear model's, after the step
                    sigma2 = ssr_lin / (n - 5)
                    t2 = tol2
                    qa = abs(p[2])
                    qb = abs(p[3])
                    rho = math.sqrt(ssr_lin / n) * max(qa, qb) / min(qa, qb) ** 2
                    if rho <= 0.1:
                        r2 = max(rho, 1e-300) ** 2
                        t2 = math.inf if r2 == 0.0 else t2 / r2
                    if step2 <= t2 * sigma2 + 1e-24 * n:
                        for i in range(5):
                            p[i] = q[i]
                        G[5, 5] = ssr_lin
                        stop = True
                    elif not (math.isfinite(step2) and positive) or n_eval >= max_iter:
                        st = FAILED if n_eval < max_iter else NOT_CONVERGED
                        if not (math.isfinite(step2) and positive):
                            st = FAILED
                        stop = True
                    break
                if solved and positive:
                    sigma2 = ssr / (n - 5)
                    small = step2 <= tol2 * sigma2
                    if predict_stop and not small and prev_step2 < math.inf \
                            and prev_step2 > 0.0:
                        rho2 = step2 / prev_step2
                        if rho2 <= 0.09:
                            rho = math.sqrt(rho2)
                            small = step2 * rho2 <= tol2 * sigma2 * (1.0 - rho) ** 2
                    if lam <= 1e-4 and small:
                        for i in range(5):
                            p[i] = q[i]
                        G[5, 5] = max(ssr - step2, 0.0)
                        stop = True
                    break                        # evaluate q
                lam = max(10.0 * lam, 1e-6)
                if lam > 1e8:
                    stop = True
                    break
            if stop:
                break
        status[j] = st
        for i in range(5):
            q_out[j, i] = p[i]
        for u in range(6):
            for v in range(6):
                G_out[j, u, v] = G[u, v]
        if st != OK:
            continue
        a = abs(p[2])
        b = abs(p[3])
        free = (G[4, 4] <= 1e-14 * max(G[0, 0], G[1, 1], G[2, 2], G[3, 3], 1e-300)
                or abs(p[2] - p[3]) <= 1e-7 * max(a, b))
        for c in range(5):                       # column c of (JᵀJ)⁻¹: JᵀJ x = e_c
            if free and c == 4:
                for u in range(5):
                    Hinv[j, u, 4] = 0.0
                break
            for u in range(5):
                for v in range(5):
                    Gn[u, v] = G[u, v]
                Gn[u, 5] = -1.0 if u == c else 0.0
            if not _solve(Gn, 0.0, free, d, W):
                for u in range(5):
                    for v in range(5):
                        Hinv[j, u, v] = np.nan
                break
            for u in range(5):
                Hinv[j, u, c] = d[u]
