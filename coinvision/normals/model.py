"""Robust fit of the precession model N(t) (Theorem 1*, docs/conventions.md §3) to a sequence of
unit normals.

N(t) = cos ψ·M̂ + sin ψ·(cos(ω_N (t − t_ref) + θ₀)·Ĝ₁ + sin(ω_N (t − t_ref) + θ₀)·Ĝ₂), with
(Ĝ₁, Ĝ₂, M̂) right-handed and ω_N > 0, so the normal turns counter-clockwise about M̂ and
ψ ∈ [0, π]. Vectors in the camera frame (docs/conventions.md §1), angles in rad, times in s.

The residual of a frame is the model's displacement from the observed normal in the observed
normal's tangent plane, along ∂N/∂β (tilt, the meridian about the line of sight Z) and along
ẑ × N (azimuth), each divided by its standard error: the ellipse's errors map to these two
directions (see :mod:`coinvision.normals.candidates`). The fit minimises a robust loss of
these whitened residuals with scipy ``least_squares``' losses and robust scaling, by a
Levenberg–Marquardt iteration with the analytic Jacobian (the model has five parameters and
a few hundred residuals: scipy's per-call overhead and finite-difference Jacobians would
dominate); the covariance of the parameters is the Gauss–Newton one, scaled up by the robust
reduced χ² when that exceeds 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from coinvision.geometry.plane import fit_plane

__all__ = [
    "PrecessionFit",
    "axis_basis",
    "fit_precession",
    "flip_model",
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


def flip_model(fit: PrecessionFit) -> PrecessionFit:
    """The model of the antipodal sequence −N(t): ψ → π − ψ, θ₀ → θ₀ + π (M̂, ω, Ĝ₁ kept).

    The covariance's ψ row and column change sign; standard errors and residuals (which are
    blind to N → −N) are unchanged.
    """
    sign = np.array([1.0, 1.0, -1.0, 1.0, 1.0])
    return replace(fit, psi=math.pi - fit.psi,
                   phase=float(np.angle(np.exp(1j * (fit.phase + math.pi)))),
                   cov=fit.cov * np.outer(sign, sign))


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
    nx, ny, nz = nv[:, 0], nv[:, 1], nv[:, 2]
    az = np.column_stack([-ny, nx, np.zeros_like(nx)])  # ẑ × N
    norm = np.sqrt(nx * nx + ny * ny)
    bad = norm < 1e-9
    az[bad] = np.array([0.0, 1.0, 0.0])
    norm[bad] = 1.0
    az /= norm[:, None]
    ax, ay = az[:, 0], az[:, 1]
    tilt = np.column_stack([ay * nz, -(ax * nz), ax * ny - ay * nx])  # az × N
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
        x = t - t_ref  # least-squares slope (np.polyfit's degree 1, in closed form)
        slope = float(np.dot(x - x.mean(), unwrapped - unwrapped.mean()) / np.dot(x - x.mean(),
                                                                                   x - x.mean()))
        if slope > 0 and abs(slope - omega) < 0.3 * omega:
            omega = float(slope)
    phase = float(np.angle(np.mean(np.exp(1j * (ph - omega * (t - t_ref))))))
    return m, float(plane.psi), float(omega), phase, t_ref


def _hac_cov(jac: np.ndarray, r: np.ndarray, n: int, f_scale: float, *,
             lag: int) -> np.ndarray | None:
    """Sandwich covariance of the fit with residuals correlated in time (Newey–West).

    ``jac`` (2n, 5) the residuals' Jacobian at the solution (tilt rows, then azimuth rows),
    ``r`` (2n,) the whitened residuals. Bread (JᵀWJ)⁻¹, meat Σ_l w_l Σ_k (g_k g_{k+l}ᵀ +
    g_{k+l} g_kᵀ) with g_k = Σ J_kᵀ W_k r_k over the frame's two residual components,
    Bartlett weights w_l = 1 − l/(lag + 1), W the soft-L1 loss's weights 1/√(1 + (r/f)²). It
    uses the residuals' actual size and their correlation over neighbouring frames (systematic
    measurement errors that vary smoothly with the coin's pose), which the Gauss–Newton
    covariance assumes away.
    """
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


def _cross(a: Any, b: Any) -> tuple[float, float, float]:
    """a × b of two 3-sequences of floats."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class _Residuals:
    """Whitened residuals of the precession model and their analytic Jacobian (5 parameters).

    Parameters x = (a₁, a₂, ψ, ω, θ₀): M̂ = unit(m̂₀ + a₁ê₁ + a₂ê₂), Ĝ₁ = unit(ê₁ − (ê₁·M̂)M̂),
    Ĝ₂ = M̂ × Ĝ₁, N = cos ψ M̂ + sin ψ (cos φ Ĝ₁ + sin φ Ĝ₂), φ = ω (t − t_ref) + θ₀. Rows: the
    displacement N − N_obs along the tilt directions / se_tilt, then along the azimuth
    directions / se_azimuth.
    """

    def __init__(self, nv: np.ndarray, dt: np.ndarray, st: np.ndarray, sa: np.ndarray,
                 m0: np.ndarray) -> None:
        e_t, e_a = tangent_frames(nv)
        self.dirs = np.concatenate([e_t, e_a])  # (2n, 3)
        self.inv_se = 1.0 / np.concatenate([st, sa])
        self.obs = np.einsum("ij,ij->i", np.concatenate([nv, nv]), self.dirs)
        self.dt = np.concatenate([dt, dt])
        e1, e2 = axis_basis(m0)
        self._m0, self._e1, self._e2 = (tuple(float(c) for c in v) for v in (m0, e1, e2))

    def frame(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M̂, Ĝ₁, Ĝ₂) at x."""
        cols = self._vectors(x, jac=False)
        return np.array(cols[0]), np.array(cols[1]), np.array(cols[2])

    def normals(self, x: np.ndarray) -> np.ndarray:
        """Model normals N(t_k) at x, (n, 3)."""
        m, g1, g2 = self.frame(x)
        ph = x[3] * self.dt[: len(self.dt) // 2] + x[4]
        return (math.cos(x[2]) * m
                + math.sin(x[2]) * (np.cos(ph)[:, None] * g1 + np.sin(ph)[:, None] * g2))

    def _vectors(self, x: np.ndarray, jac: bool) -> list[tuple[float, float, float]]:
        """M̂, Ĝ₁, Ĝ₂ and, if ``jac``, their derivatives along a₁ then a₂ (3-vectors on
        Python floats: numpy's per-call cost would dominate at this size)."""
        e1, e2, m0 = self._e1, self._e2, self._m0
        a1, a2 = float(x[0]), float(x[1])
        u = [m0[i] + a1 * e1[i] + a2 * e2[i] for i in range(3)]
        nu = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        m = [c / nu for c in u]
        e1m = e1[0] * m[0] + e1[1] * m[1] + e1[2] * m[2]
        v = [e1[i] - e1m * m[i] for i in range(3)]
        nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        g1 = [c / nv for c in v]
        g2 = _cross(m, g1)
        cols = [tuple(m), tuple(g1), g2]
        if jac:
            for e in (e1, e2):
                em = e[0] * m[0] + e[1] * m[1] + e[2] * m[2]
                dm = [(e[i] - em * m[i]) / nu for i in range(3)]
                e1dm = e1[0] * dm[0] + e1[1] * dm[1] + e1[2] * dm[2]
                dv = [-e1dm * m[i] - e1m * dm[i] for i in range(3)]
                gdv = g1[0] * dv[0] + g1[1] * dv[1] + g1[2] * dv[2]
                dg1 = [(dv[i] - gdv * g1[i]) / nv for i in range(3)]
                c1, c2 = _cross(dm, g1), _cross(m, dg1)
                cols += [tuple(dm), tuple(dg1), (c1[0] + c2[0], c1[1] + c2[1], c1[2] + c2[2])]
        return cols

    def __call__(self, x: np.ndarray, jac: bool = True
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """Residuals (2n,) and, if ``jac``, the Jacobian (2n, 5) at x."""
        cols = self._vectors(x, jac)
        p = self.dirs @ np.array(cols).T  # (2n, 3 or 9)
        cpsi, spsi = math.cos(x[2]), math.sin(x[2])
        ph = x[3] * self.dt + x[4]
        cph, sph = np.cos(ph), np.sin(ph)
        circ = cph * p[:, 1] + sph * p[:, 2]
        r = (cpsi * p[:, 0] + spsi * circ - self.obs) * self.inv_se
        if not jac:
            return r, None
        dphase = spsi * (cph * p[:, 2] - sph * p[:, 1])
        j = np.empty((len(r), 5))
        j[:, 0] = cpsi * p[:, 3] + spsi * (cph * p[:, 4] + sph * p[:, 5])
        j[:, 1] = cpsi * p[:, 6] + spsi * (cph * p[:, 7] + sph * p[:, 8])
        j[:, 2] = cpsi * circ - spsi * p[:, 0]
        j[:, 3] = dphase * self.dt
        j[:, 4] = dphase
        j *= self.inv_se[:, None]
        return r, j


def _rho(loss: str, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ρ(z), ρ'(z), ρ''(z) of scipy ``least_squares``' robust losses (z = (r/f)²)."""
    if loss == "linear":
        return z, np.ones_like(z), np.zeros_like(z)
    if loss == "soft_l1":
        t = 1.0 + z
        st = np.sqrt(t)
        return 2.0 * (st - 1.0), 1.0 / st, -0.5 / (t * st)
    if loss == "huber":
        big = z > 1.0
        sz = np.sqrt(np.where(big, z, 1.0))
        return (np.where(big, 2.0 * sz - 1.0, z), np.where(big, 1.0 / sz, 1.0),
                np.where(big, -0.5 / (sz * np.where(big, z, 1.0)), 0.0))
    if loss == "cauchy":
        t = 1.0 + z
        return np.log1p(z), 1.0 / t, -1.0 / (t * t)
    if loss == "arctan":
        t = 1.0 + z * z
        return np.arctan(z), 1.0 / t, -2.0 * z / (t * t)
    raise ValueError(f"unknown loss {loss!r}: one of linear, soft_l1, huber, cauchy, arctan")


def _robust(loss: str, f_scale: float, r: np.ndarray, j: np.ndarray | None
            ) -> tuple[float, np.ndarray, np.ndarray | None]:
    """Cost ½Σf²ρ((r/f)²) and the residuals and Jacobian scaled as scipy ``least_squares``
    does (Triggs' correction: J·√(ρ' + 2ρ''r²), r·ρ'/√(…)), so that the Gauss–Newton step of
    the scaled system is the robust one and Jᵀ J its Hessian approximation."""
    if loss == "linear":
        return 0.5 * float(r @ r), r, j
    f2 = f_scale * f_scale
    if loss == "soft_l1":
        # ρ' + 2ρ''z = 1/(t√t) with t = 1 + z (the same quantities, fewer array passes)
        t = 1.0 + (r * r) / f2
        st = np.sqrt(t)
        scale = np.sqrt(np.maximum(1.0 / (t * st), np.finfo(float).eps))
        cost = f2 * float(np.sum(st - 1.0))
        return cost, r / (st * scale), None if j is None else j * scale[:, None]
    rho0, rho1, rho2 = _rho(loss, (r * r) / f2)
    cost = 0.5 * f2 * float(np.sum(rho0))
    scale = rho1 + 2.0 * (rho2 / f2) * r * r
    scale = np.sqrt(np.maximum(scale, np.finfo(float).eps))
    return cost, r * (rho1 / scale), None if j is None else j * scale[:, None]


def _levenberg_marquardt(res: _Residuals, x0: np.ndarray, x_scale: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray, *, loss: str, f_scale: float,
                         max_nfev: int) -> tuple[np.ndarray, bool]:
    """Minimise the robust cost of ``res`` from x0 within the box (projected LM steps; a
    parameter on a bound with the gradient pushing outward is held there for the step).

    Returns (x, converged). Converged: the Gauss–Newton
    decrement gᵀ(JᵀJ)⁻¹g (the cost reduction a full step would bring, ×2) is below 1e-13 of
    the cost, or no step longer than 1e-10 of ``x_scale`` reduces the cost.
    """
    x = np.clip(x0, lower, upper)
    r, j = res(x)
    cost, rs, js = _robust(loss, f_scale, r, j)
    nfev = 1
    lam = 1e-3
    nu = 2.0
    converged = False
    floor = 1.0 / (x_scale * x_scale)  # damping metric floor: steps in x_scale units
    while nfev < max_nfev:
        a = js.T @ js
        g = js.T @ rs
        # active set: a parameter on its bound with the descent direction outward stays put
        free = ~(((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)))
        if not free.all():
            a, g = a[np.ix_(free, free)], g[free]
        dmp = np.diag(np.maximum(np.diag(a), floor[free]))
        try:
            dec = -float(g @ np.linalg.solve(a + 1e-12 * dmp, -g))
        except np.linalg.LinAlgError:
            dec = math.inf
        if dec <= 1e-13 * cost:
            converged = True
            break
        accepted = False
        while nfev < max_nfev:
            step = np.zeros_like(x)
            try:
                step[free] = np.linalg.solve(a + lam * dmp, -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = np.clip(x + step, lower, upper)
            r_new, j_new = res(x_new)  # with the Jacobian: most trial steps are taken
            nfev += 1
            cost_new = math.inf
            if np.all(np.isfinite(r_new)):
                cost_new, rs_new, js_new = _robust(loss, f_scale, r_new, j_new)
            if cost_new < cost:
                # gain ratio ρ of the actual to the predicted reduction: Nielsen's update
                pred = float(step[free] @ (lam * (dmp @ step[free]) - g))
                rho = (cost - cost_new) / (0.5 * pred) if pred > 0 else 1.0
                lam = max(lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), 1e-12)
                nu = 2.0
                x, cost, rs, js = x_new, cost_new, rs_new, js_new
                accepted = True
                break
            if np.all(np.abs(x_new - x) <= 1e-10 * x_scale) or lam > 1e12:
                converged = True  # no descent left at this resolution: a minimum
                break
            lam *= nu
            nu *= 2.0
        if not accepted:
            break
    return x, converged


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
        Robust loss, one of scipy ``least_squares``' ("linear", "soft_l1", "huber",
        "cauchy", "arctan"), and its scale (in σ units).
    omega_bounds : (float, float), optional
        Keep ω_N within these bounds, rad/s (e.g. around a model-free estimate).
    max_nfev : int
        Cap on the residual evaluations of the Levenberg–Marquardt iteration (``converged``
        is False if it is reached).
    hac : bool
        Also compute the sandwich covariance with residuals correlated over half a revolution
        of frames (:func:`_hac_cov`) and raise each standard error to it where larger.

    Returns
    -------
    PrecessionFit
    """
    nv, t = np.asarray(normals, float), np.asarray(t, float)
    st, sa = np.asarray(se_tilt, float), np.asarray(se_azimuth, float)
    m0, psi0, om0, ph0, t_ref = init
    m0 = np.asarray(m0, float) / np.linalg.norm(m0)
    res = _Residuals(nv, t - t_ref, st, sa, m0)
    x0 = np.array([0.0, 0.0, psi0, om0, ph0])
    scale = np.array([0.01, 0.01, 0.01, 0.01 * max(om0, 1.0), 0.01])
    lower = np.full(5, -np.inf)
    upper = np.full(5, np.inf)
    if omega_bounds is not None:
        lower[3], upper[3] = omega_bounds
        x0[3] = min(max(x0[3], lower[3] * (1 + 1e-9)), upper[3] * (1 - 1e-9))
    x, success = _levenberg_marquardt(res, x0, scale, lower, upper, loss=loss,
                                           f_scale=f_scale, max_nfev=max_nfev)
    x = x.copy()
    psi = math.remainder(float(x[2]), 2 * math.pi)  # in (−π, π]; unchanged if in [0, π]
    if psi < 0:  # ψ → −ψ is the same circle with the phase shifted by π
        psi, x[4] = -psi, x[4] + math.pi
    x[2] = psi
    # the tangent-plane residuals cannot tell N from −N: (ψ, θ₀) and (π − ψ, θ₀ + π) fit
    # equally well; take the one that agrees with the data in sign
    if float(np.sum(res.normals(x) * nv)) < 0:
        x[2], x[4] = math.pi - x[2], x[4] + math.pi
    x[4] = float(np.angle(np.exp(1j * x[4])))
    n = len(t)
    r, j_x = res(x)
    per_frame = np.hypot(r[:n], r[n:])
    jac = _robust(loss, f_scale, r, j_x)[2]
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
        cov_h = _hac_cov(j_x, r, n, f_scale if loss != "linear" else math.inf, lag=lag)
        if cov_h is not None:
            cov = _larger(cov, cov_h)
    m, g1, _ = res.frame(x)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return PrecessionFit(axis=m, psi=float(x[2]), omega=float(x[3]), phase=float(x[4]),
                         t_ref=float(t_ref), g1=g1, cov=cov, se_psi=float(se[2]),
                         se_omega=float(se[3]), se_axis=float(np.hypot(se[0], se[1])),
                         scale2=scale2, residuals=per_frame, n=n,
                         converged=bool(success) and x[3] > 0)
