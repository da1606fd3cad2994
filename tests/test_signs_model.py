"""The precession-model fit (normals.model): analytic Jacobian, the hand-written robust LM
against scipy ``least_squares`` on an independently written residual, antipodes, bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from coinvision.normals.model import (
    _Residuals,
    axis_basis,
    fit_precession,
    flip_model,
    initial_guess,
    model_normals,
    tangent_frames,
)
from coinvision.physics.precession import precession_normals

OMEGA = 2 * math.pi * 38.0


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _toss(rng, *, axis, psi, n=80, fps=600.0, noise=0.002, outliers=0):
    """Noisy time-stamped normals on a precession circle, with their tilt/azimuth errors."""
    t = np.arange(n) / fps + rng.uniform(0, 0.01)
    nv = precession_normals(t, axis=_unit(axis), psi=psi, omega_n=OMEGA,
                            phase=float(rng.uniform(0, 2 * math.pi)))
    st = rng.uniform(0.5, 2.0, n) * noise
    sa = rng.uniform(0.5, 2.0, n) * noise
    e_t, e_a = tangent_frames(nv)
    nv = nv + (rng.normal(size=n) * st)[:, None] * e_t + (rng.normal(size=n) * sa)[:, None] * e_a
    for k in rng.choice(n, outliers, replace=False):
        nv[k] += rng.normal(scale=0.2, size=3)
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    return t, nv, st, sa


def _scipy_fit(t, nv, st, sa, init, loss, f_scale, bounds=None):
    """Reference: scipy least_squares on a residual built from model_normals (public API)."""
    m0, psi0, om0, ph0, t_ref = init
    m0 = _unit(m0)
    e1, e2 = axis_basis(m0)
    e_t, e_a = tangent_frames(nv)

    def resid(x):
        m = _unit(m0 + x[0] * e1 + x[1] * e2)
        r = model_normals(t, m, x[2], x[3], x[4], t_ref=t_ref, g1=e1) - nv
        return np.concatenate([np.sum(r * e_t, axis=1) / st, np.sum(r * e_a, axis=1) / sa])

    lo, hi = np.full(5, -np.inf), np.full(5, np.inf)
    x0 = np.array([0.0, 0.0, psi0, om0, ph0])
    if bounds is not None:
        lo[3], hi[3] = bounds
        x0[3] = min(max(x0[3], lo[3] * (1 + 1e-9)), hi[3] * (1 - 1e-9))
    res = least_squares(resid, x0, loss=loss, f_scale=f_scale, bounds=(lo, hi),
                        x_scale=np.array([0.01, 0.01, 0.01, 0.01 * om0, 0.01]),
                        xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    return res, _unit(m0 + res.x[0] * e1 + res.x[1] * e2)


@pytest.mark.parametrize("axis", [(0, 0, 1), (0, 0, -1), (1, 0, 0), (0.3, -0.8, 0.5),
                                  (0.1, 0.1, 0.9)])
@pytest.mark.parametrize("psi", [0.05, 1.0, math.pi / 2, 2.6])
def test_analytic_jacobian_matches_central_differences(rng, axis, psi):
    """Sweep: axis along ±Z, ⊥ Z, oblique and near the basis helper's switch; ψ 0…π."""
    t, nv, st, sa = _toss(rng, axis=axis, psi=psi, n=30)
    res = _Residuals(nv, t - t.mean(), st, sa, _unit(np.asarray(axis) + 0.05))
    x = np.array([0.02, -0.03, psi + 0.01, OMEGA * 1.01, 0.4])
    r, jac = res(x)
    num = np.empty_like(jac)
    for j in range(5):
        h = 1e-6 * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        num[:, j] = (res(xp, jac=False)[0] - res(xm, jac=False)[0]) / (2 * h)
    np.testing.assert_allclose(jac, num, rtol=0, atol=1e-6 * np.abs(num).max())
    assert np.array_equal(r, res(x, jac=False)[0])


@pytest.mark.parametrize("loss", ["linear", "soft_l1", "huber", "cauchy", "arctan"])
def test_fit_equals_scipy_least_squares(rng, loss):
    """Same robust objective, same minimum: parameters agree to 1e-3 of their std errors."""
    t, nv, st, sa = _toss(rng, axis=(0.2, 0.5, 0.84), psi=1.2, outliers=3)
    init = initial_guess(nv, t)
    fit = fit_precession(nv, t, se_tilt=st, se_azimuth=sa, init=init, loss=loss, f_scale=3.0)
    ref, axis = _scipy_fit(t, nv, st, sa, init, loss, 3.0)
    assert fit.converged
    assert abs(fit.psi - ref.x[2]) <= 1e-3 * fit.se_psi
    assert abs(fit.omega - ref.x[3]) <= 1e-3 * fit.se_omega
    assert math.acos(min(1.0, float(fit.axis @ axis))) <= 1e-3 * fit.se_axis + 1e-9
    # the covariance is scipy's Gauss–Newton one (robust-scaled Jacobian at the solution)
    cov_ref = np.linalg.pinv(ref.jac.T @ ref.jac) * fit.scale2
    np.testing.assert_allclose(np.sqrt(np.diag(fit.cov)), np.sqrt(np.diag(cov_ref)),
                               rtol=1e-4)


def test_fit_with_omega_bounds_equals_scipy(rng):
    """An active bound on ω: the fit stops on it, with scipy's constrained minimum."""
    t, nv, st, sa = _toss(rng, axis=(0.0, 0.6, 0.8), psi=0.9)
    init = initial_guess(nv, t)
    bounds = (OMEGA * 1.002, OMEGA * 1.05)
    fit = fit_precession(nv, t, se_tilt=st, se_azimuth=sa, init=init, omega_bounds=bounds)
    ref, _ = _scipy_fit(t, nv, st, sa, init, "soft_l1", 3.0, bounds=bounds)
    assert fit.converged
    assert fit.omega == pytest.approx(bounds[0], rel=1e-9)
    assert ref.x[3] == pytest.approx(bounds[0], rel=1e-7)
    assert abs(fit.psi - ref.x[2]) <= 1e-6


@pytest.mark.parametrize("psi", [0.4, 1.5, 2.7])
def test_antipodal_start_gives_the_data_s_own_sign(rng, psi):
    """The tangent-plane residuals cannot tell N from −N; the fit takes the data's sign, from
    a start on the antipodal circle too, and the data's negation gives π − ψ."""
    axis = _unit((0.3, -0.4, 0.87))
    t, nv, st, sa = _toss(rng, axis=axis, psi=psi)
    init = initial_guess(nv, t)
    anti = (init[0], math.pi - init[1], init[2], init[3] + math.pi, init[4])
    for start in (init, anti):
        fit = fit_precession(nv, t, se_tilt=st, se_azimuth=sa, init=start)
        assert fit.psi == pytest.approx(psi, abs=5 * fit.se_psi + 1e-4)
        assert float(fit.axis @ axis) > 0.999
        assert np.all(np.sum(fit.predict(t) * nv, axis=1) > 0.99)
    neg = fit_precession(-nv, t, se_tilt=st, se_azimuth=sa, init=initial_guess(-nv, t))
    assert neg.psi == pytest.approx(math.pi - psi, abs=5 * neg.se_psi + 1e-4)


def test_flip_model_predicts_the_antipodes(rng):
    t, nv, st, sa = _toss(rng, axis=(0.5, 0.5, 0.7), psi=1.1)
    fit = fit_precession(nv, t, se_tilt=st, se_azimuth=sa, init=initial_guess(nv, t))
    flipped = flip_model(fit)
    np.testing.assert_allclose(flipped.predict(t), -fit.predict(t), atol=1e-12)
    assert flipped.psi == pytest.approx(math.pi - fit.psi)
    assert flipped.se_psi == fit.se_psi
    np.testing.assert_allclose(np.diag(flipped.cov), np.diag(fit.cov))
