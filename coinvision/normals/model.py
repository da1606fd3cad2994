"""Robust fit of the precession model N(t) (Theorem 1*, GUIDE §3) to a sequence of unit normals.

N(t) = cos ψ·M̂ + sin ψ·(cos(ω_N (t − t_ref) + θ₀)·Ĝ₁ + sin(ω_N (t − t_ref) + θ₀)·Ĝ₂), with
(Ĝ₁, Ĝ₂, M̂) right-handed and ω_N > 0, so the normal turns counter-clockwise about M̂ and
ψ ∈ [0, π]. Vectors in the camera frame (GUIDE §1), angles in rad, times in s.

The residual of a frame is the model's displacement from the observed normal in the observed
normal's tangent plane, along ∂N/∂β (tilt, the meridian about the line of sight Z) and along
ẑ × N (azimuth), each divided by its standard error: the ellipse's errors map to these two
directions (see :mod:`coinvision.normals.candidates`). The fit minimises a robust loss of
these whitened residuals (scipy ``least_squares``); the covariance of the parameters is the
Gauss–Newton one, scaled up by the robust reduced χ² when that exceeds 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from coinvision.geometry.plane import fit_plane

__all__ = [
    "PrecessionFit",
    "axis_basis",
    "fit_precession",
    "initial_guess",
    "model_normals",
    "tangent_frames",
]

_MEDIAN_CHI2_2 = 2.0 * math.log(2.0)
"""Median of a χ² variable with 2 degrees of freedom."""


def axis_basis(m0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit (ê₁, ê₂) with (ê₁, ê₂, m̂₀) right-handed; ê₁ from ẑ (x̂ if |m̂₀_Z| ≥ 0.9)."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(m0[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = helper - (helper @ m0) * m0
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(m0, e1)


@dataclass(frozen=True)
class PrecessionFit:
    """A fitted precession model (camera frame; rad, rad/s, s).

    Parameters
    ----------
    axis : numpy.ndarray
        (3,) unit M̂ (the normal turns counter-clockwise about it).
    psi : float
        ψ = ∠(N, M̂), rad, in [0, π].
    omega : float
        ω_N, rad/s (> 0).
    phase : float
        θ₀, rad, the phase at ``t_ref`` from ``g1`` toward M̂ × ``g1``.
    t_ref : float
        Reference time, s.
    g1 : numpy.ndarray
        (3,) unit Ĝ₁ ⊥ M̂ defining the phase origin.
    cov : numpy.ndarray
        5×5 covariance of (axis tilt 1, axis tilt 2 [rad], ψ [rad], ω [rad/s], θ₀ [rad]).
    se_psi, se_omega, se_axis : float
        Standard errors of ψ (rad), ω_N (rad/s) and of M̂'s direction (rad, RMS of the two).
    scale2 : float
        The factor (≥ 1) applied to the Gauss–Newton covariance: robust reduced χ².
    residuals : numpy.ndarray
        (n,) whitened residual norm of each frame (σ units).
    n : int
        Frames fitted.
    converged : bool
        The optimiser reported success.
    """

    axis: np.ndarray
    psi: float
    omega: float
    phase: float
    t_ref: float
    g1: np.ndarray
    cov: np.ndarray = field(repr=False)
    se_psi: float
    se_omega: float
    se_axis: float
    scale2: float
    residuals: np.ndarray = field(repr=False)
    n: int
    converged: bool

    def predict(self, t: np.ndarray | float) -> np.ndarray:
        """Model normals at times ``t`` (s), shape (n, 3)."""
        return model_normals(np.atleast_1d(np.asarray(t, float)), self.axis, self.psi,
                             self.omega, self.phase, t_ref=self.t_ref, g1=self.g1)


def model_normals(t: np.ndarray, axis: np.ndarray, psi: float, omega: float, phase: float, *,
                  t_ref: float = 0.0, g1: np.ndarray | None = None) -> np.ndarray:
    """N(t) of Theorem 1* with phase origin Ĝ₁ (default: from :func:`axis_basis`), (n, 3)."""
    m = np.asarray(axis, float) / np.linalg.norm(axis)
    if g1 is None:
        g1 = axis_basis(m)[0]
    g1 = g1 - (g1 @ m) * m
    g1 = g1 / np.linalg.norm(g1)
    g2 = np.cross(m, g1)
    ph = omega * (np.asarray(t, float) - t_ref) + phase
    return (math.cos(psi) * m[None, :]
            + math.sin(psi) * (np.cos(ph)[:, None] * g1 + np.sin(ph)[:, None] * g2))


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tilt (∂N/∂β) and azimuth (ẑ × N) directions at each normal, each (n, 3)."""
    nv = np.asarray(normals, float)
    az = np.cross(np.array([0.0, 0.0, 1.0]), nv)
    norm = np.linalg.norm(az, axis=1)
    bad = norm < 1e-9
    az[bad] = np.array([0.0, 1.0, 0.0])
    norm[bad] = 1.0
    az /= norm[:, None]
    tilt = np.cross(az, nv)
    tilt /= np.linalg.norm(tilt, axis=1)[:, None]
    return tilt, az


def initial_guess(normals: np.ndarray, t: np.ndarray, *, weights: np.ndarray | None = None,
                  omega: float | None = None) -> tuple[np.ndarray, float, float, float, float]:
    """Start values (axis, ψ, ω, θ₀, t_ref) from the plane fit and the mean angular step.

    ω is the weighted median of the wrapped phase steps about the plane's axis over the
    time steps (neighbours must be less than half a turn apart), refined by a straight-line
    fit of the phases unwrapped with it; θ₀ is the phase at t_ref = mean time.
    """
    nv, t = np.asarray(normals, float), np.asarray(t, float)
    plane = fit_plane(nv, times=t, weights=weights)
    m = plane.axis
    g1, g2 = axis_basis(m)
    ph = np.arctan2(nv @ g2, nv @ g1)
    t_ref = float(np.mean(t))
    if omega is None:
        dph = np.angle(np.exp(1j * np.diff(ph)))
        dt = np.diff(t)
        ok = dt > 0
        rates = dph[ok] / dt[ok]
        omega = float(np.median(rates)) if len(rates) else 1.0
        if omega <= 0:
            omega = float(abs(omega)) or 1.0
    pred = ph[0] + omega * (t - t[0])
    unwrapped = pred + np.angle(np.exp(1j * (ph - pred)))
    if len(t) >= 3 and np.ptp(t) > 0:
        slope, _icpt = np.polyfit(t - t_ref, unwrapped, 1)
        if slope > 0 and abs(slope - omega) < 0.3 * omega:
            omega = float(slope)
    phase = float(np.angle(np.mean(np.exp(1j * (ph - omega * (t - t_ref))))))
    return m, float(plane.psi), float(omega), phase, t_ref


def _hac_cov(resid: Any, x: np.ndarray, r: np.ndarray, n: int, f_scale: float, *,
             lag: int) -> np.ndarray | None:
    """Sandwich covariance of the fit with residuals correlated in time (Newey–West).

    Bread (JᵀWJ)⁻¹, meat Σ_l w_l Σ_k (g_k g_{k+l}ᵀ + g_{k+l} g_kᵀ) with g_k = Σ J_kᵀ W_k r_k
    over the frame's two residual components, Bartlett weights w_l = 1 − l/(lag + 1), W the
    soft-L1 loss's weights 1/√(1 + (r/f)²). It uses the residuals' actual size and their
    correlation over neighbouring frames (systematic measurement errors that vary smoothly
    with the coin's pose), which the Gauss–Newton covariance assumes away.
    """
    jac = np.empty((2 * n, 5))
    for j in range(5):
        h = 1e-6 * max(1.0, abs(float(x[j])))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        jac[:, j] = (resid(xp) - resid(xm)) / (2 * h)
    w = 1.0 / np.sqrt(1.0 + (r / f_scale) ** 2) if math.isfinite(f_scale) else np.ones_like(r)
    jw = jac * w[:, None]
    try:
        bread = np.linalg.pinv(jac.T @ jw)
    except np.linalg.LinAlgError:
        return None
    g = jw * r[:, None]
    g = g[:n] + g[n:]  # (n, 5) per-frame scores
    meat = g.T @ g
    for ell in range(1, lag + 1):
        wl = 1.0 - ell / (lag + 1.0)
        c = g[:-ell].T @ g[ell:]
        meat += wl * (c + c.T)
    cov = bread @ meat @ bread
    if not np.all(np.isfinite(cov)):
        return None
    return cov


def _larger(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` with each parameter's standard error raised to ``b``'s where that is larger
    (correlations of ``a`` kept)."""
    da, db = np.sqrt(np.maximum(np.diag(a), 0)), np.sqrt(np.maximum(np.diag(b), 0))
    f = np.maximum(da, db) / np.where(da > 0, da, 1.0)
    return a * np.outer(f, f)


def fit_precession(normals: np.ndarray, t: np.ndarray, *, se_tilt: np.ndarray,
                   se_azimuth: np.ndarray, init: tuple[np.ndarray, float, float, float, float],
                   loss: str = "soft_l1", f_scale: float = 3.0,
                   omega_bounds: tuple[float, float] | None = None,
                   max_nfev: int = 200, hac: bool = False) -> PrecessionFit:
    """Fit (M̂, ψ, ω_N, θ₀) to time-stamped unit normals with a robust loss.

    Parameters
    ----------
    normals : array_like, shape (n, 3)
        Observed unit normals (signs resolved), camera frame.
    t : array_like, shape (n,)
        Times, s.
    se_tilt, se_azimuth : array_like, shape (n,), keyword-only
        Angular standard errors (rad) along ∂N/∂β and ẑ × N.
    init : (axis, psi, omega, phase, t_ref)
        Start values, e.g. from :func:`initial_guess`.
    loss, f_scale : str, float
        scipy ``least_squares`` robust loss and its scale (in σ units).
    omega_bounds : (float, float), optional
        Keep ω_N within these bounds, rad/s (e.g. around a model-free estimate).
    hac : bool
        Also compute the sandwich covariance with residuals correlated over half a revolution
        of frames (:func:`_hac_cov`) and raise each standard error to it where larger.

    Returns
    -------
    PrecessionFit
    """
    nv, t = np.asarray(normals, float), np.asarray(t, float)
    st, sa = np.asarray(se_tilt, float), np.asarray(se_azimuth, float)
    e_t, e_a = tangent_frames(nv)
    m0, psi0, om0, ph0, t_ref = init
    m0 = np.asarray(m0, float) / np.linalg.norm(m0)
    e1, e2 = axis_basis(m0)
    dt = t - t_ref

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = m0 + x[0] * e1 + x[1] * e2
        m = m / np.linalg.norm(m)
        g1 = e1 - (e1 @ m) * m
        g1 = g1 / np.linalg.norm(g1)
        return m, g1, np.cross(m, g1)

    def resid(x: np.ndarray) -> np.ndarray:
        m, g1, g2 = unpack(x)
        ph = x[3] * dt + x[4]
        nm = (math.cos(x[2]) * m + math.sin(x[2]) * (np.cos(ph)[:, None] * g1
                                                      + np.sin(ph)[:, None] * g2))
        r = nm - nv
        return np.concatenate([np.einsum("ij,ij->i", r, e_t) / st,
                               np.einsum("ij,ij->i", r, e_a) / sa])

    x0 = np.array([0.0, 0.0, psi0, om0, ph0])
    scale = np.array([0.01, 0.01, 0.01, 0.01 * max(om0, 1.0), 0.01])
    lower = np.full(5, -np.inf)
    upper = np.full(5, np.inf)
    if omega_bounds is not None:
        lower[3], upper[3] = omega_bounds
        x0[3] = min(max(x0[3], lower[3] * (1 + 1e-9)), upper[3] * (1 - 1e-9))
    res = least_squares(resid, x0, loss=loss, f_scale=f_scale, x_scale=scale,
                        bounds=(lower, upper), max_nfev=max_nfev, method="trf")
    x = res.x
    if x[2] < 0:  # ψ → −ψ is the same circle with the phase shifted by π
        x[2], x[4] = -x[2], x[4] + math.pi
    if x[2] > math.pi:
        x[2] = 2 * math.pi - x[2]
    x[4] = float(np.angle(np.exp(1j * x[4])))
    r = resid(x)
    n = len(t)
    per_frame = np.hypot(r[:n], r[n:])
    jac = res.jac
    jtj = jac.T @ jac
    try:
        cov = np.linalg.pinv(jtj)
    except np.linalg.LinAlgError:
        cov = np.full((5, 5), np.inf)
    scale2 = max(1.0, float(np.median(per_frame**2)) / _MEDIAN_CHI2_2)
    cov = cov * scale2
    if hac and n > 5:
        # lag: the frames in half a revolution (errors that follow the pose correlate)
        per_rev = n * 2 * math.pi / max(abs(float(x[3])) * max(float(np.ptp(t)), 1e-9), 1e-9)
        lag = min(max(2, round(0.5 * per_rev)), n - 1)
        cov_h = _hac_cov(resid, x, r, n, f_scale if loss != "linear" else math.inf, lag=lag)
        if cov_h is not None:
            cov = _larger(cov, cov_h)
    m, g1, _ = unpack(x)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return PrecessionFit(axis=m, psi=float(x[2]), omega=float(x[3]), phase=float(x[4]),
                         t_ref=float(t_ref), g1=g1, cov=cov, se_psi=float(se[2]),
                         se_omega=float(se[3]), se_axis=float(np.hypot(se[0], se[1])),
                         scale2=scale2, residuals=per_frame, n=n,
                         converged=bool(res.success) and x[3] > 0)
