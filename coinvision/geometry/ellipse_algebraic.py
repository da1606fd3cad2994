"""The algebraic ellipse fits on centred, scaled coordinates: Halir–Flusser's direct fit and
AMS (Taubin), and the step from normalised coefficients to a fit with rms and covariance.

Private to :mod:`coinvision.geometry.ellipse`, whose public fits call these (conventions:
``docs/conventions.md`` §1; near edge-on AMS stays near maximum likelihood where the direct fit
does not, ``docs/conventions.md`` §6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coinvision.geometry.ellipse_distance import (
    _covariance,
    _sampson_gram,
)
from coinvision.geometry.ellipse_model import (
    _AMS_MAX_AXIS,
    _HALF_PI,
    Ellipse,
    EllipseFit,
    EllipseFitConfig,
    FitFailure,
    _conic_to_params_floats,
)
from coinvision.geometry.ellipse_refine import _evaluate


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
    normalised parameters (docs/conventions.md §1 through :meth:`Ellipse.from_cv2_box`), or
    None if it gives no proper ellipse. Near maximum likelihood (docs/conventions.md §6: b/a
    0.08 ring 0.0013 vs 0.0012; Fitzgibbon 0.0046), it starts the refinement a step or more
    closer than the direct fit; its float32 rounding (~1e-7 relative) is removed by the
    refinement's first step.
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
                G = _evaluate(pr.xy, pn)
                H, r = G[:5, :5], None
                ssr = float(G[5, 5])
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


