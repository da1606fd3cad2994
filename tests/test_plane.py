"""Plane fit to unit normals (docs/conventions.md §3 / §5.2): axis M̂, d = cos ψ, orientation."""

from __future__ import annotations

import numpy as np
import pytest

from coinvision.geometry.plane import fit_plane


def _frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random right-handed orthonormal frame (G1, G2, M), G1 × G2 = M."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q[:, 0], q[:, 1], q[:, 2]


def _circle(rng, psi, n=40, omega=2 * np.pi * 38, fps=600.0, noise=0.0):
    """Time-ordered normals turning counter-clockwise about M (dN/dt = ω M × N, ω > 0)."""
    g1, g2, m = _frame(rng)
    t = np.arange(n) / fps
    ph = omega * t + rng.uniform(0, 2 * np.pi)
    nrm = (np.cos(psi) * m[None, :]
           + np.sin(psi) * (np.cos(ph)[:, None] * g1 + np.sin(ph)[:, None] * g2))
    if noise:
        nrm = nrm + rng.normal(scale=noise, size=nrm.shape)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return nrm, t, m


def test_circle_construction_turns_counter_clockwise(rng):
    nrm, t, m = _circle(rng, 1.0)
    dndt = (nrm[2:] - nrm[:-2]) / (t[2:] - t[:-2])[:, None]
    # central differences on a uniform circle point along the tangent ω M × N
    cross = np.cross(m, nrm[1:-1])
    cosang = np.sum(dndt * cross, axis=1) / np.linalg.norm(dndt, axis=1) / np.linalg.norm(
        cross, axis=1)
    np.testing.assert_allclose(cosang, 1.0, atol=1e-9)


PSIS = [0.05, 0.3, np.pi / 4, 1.2, 1.48, np.pi / 2, 1.7, 2.4, 3 * np.pi / 4, 3.0]


@pytest.mark.parametrize("psi", PSIS)
def test_exact_circle_recovers_axis_and_psi(rng, psi):
    nrm, t, m = _circle(rng, psi)
    fit = fit_plane(nrm, times=t)
    assert fit.orientation == "rotation" and fit.rotation > 0
    np.testing.assert_allclose(fit.axis, m, atol=1e-9)
    assert fit.psi == pytest.approx(psi, abs=1e-9)
    assert fit.d == pytest.approx(np.cos(psi), abs=1e-12)
    assert (fit.d < 0) == (psi > np.pi / 2)
    assert fit.rms < 1e-12 and fit.n == len(nrm)


@pytest.mark.parametrize("psi", [0.4, 1.2, 2.0])
def test_reversed_time_flips_the_axis(rng, psi):
    nrm, t, m = _circle(rng, psi)
    fit = fit_plane(nrm, times=-t)
    np.testing.assert_allclose(fit.axis, -m, atol=1e-9)
    assert fit.psi == pytest.approx(np.pi - psi, abs=1e-9)


def test_shuffled_input_is_ordered_by_time(rng):
    nrm, t, m = _circle(rng, 2.1)
    perm = rng.permutation(len(t))
    fit = fit_plane(nrm[perm], times=t[perm])
    np.testing.assert_allclose(fit.axis, m, atol=1e-9)


@pytest.mark.parametrize("psi", [0.5, 2.3])
def test_without_times_d_is_non_negative(rng, psi):
    nrm, _, _ = _circle(rng, psi)
    fit = fit_plane(nrm)
    assert fit.orientation == "d>=0" and np.isnan(fit.rotation)
    assert fit.d >= 0
    assert fit.psi == pytest.approx(min(psi, np.pi - psi), abs=1e-9)


@pytest.mark.parametrize("psi", [0.6, 1.45, 2.5])
def test_noisy_circle(rng, psi):
    sigma = 0.01
    errs, rms = [], []
    for _ in range(30):
        nrm, t, m = _circle(rng, psi, n=30, noise=sigma)
        fit = fit_plane(nrm, times=t)
        assert fit.axis @ m > 0.99
        errs.append(fit.psi - psi)
        rms.append(fit.rms)
    # After renormalisation the noise along M̂ has sd σ·sin ψ; 3 of n dof go to the fit.
    sd_axial = sigma * np.sin(psi)
    assert np.sqrt(np.mean(np.square(rms))) == pytest.approx(sd_axial * np.sqrt(27 / 30),
                                                              rel=0.1)
    errs = np.array(errs)
    # ψ = acos d with d the mean axial component: d's error is ≈ sd_axial/√n, so ψ's is
    # ≈ sd_axial/(√n·sin ψ) = σ/√n per fit; an rms over 30 fits is within ~13 % (1/√60) of
    # it, so 1.5× is a 4-sd bound (the old bound 2·sd_axial/√n lacked the 1/sin ψ: only
    # 1.1× above the expectation at ψ = 0.6 and 2.5, it failed 3 seeds in 20)
    rmse = np.sqrt(np.mean(errs**2))
    assert rmse < 1.5 * sigma / np.sqrt(30)
    assert abs(np.mean(errs)) < 4 * rmse / np.sqrt(30)


def test_fit_minimises_the_least_squares_objective(rng):
    nrm, t, _ = _circle(rng, 1.3, n=25, noise=0.03)
    w = rng.uniform(0.2, 2.0, len(nrm))
    fit = fit_plane(nrm, times=t, weights=w)

    def objective(m):
        d = np.sum(w * (nrm @ m)) / w.sum()
        return np.sum(w * (nrm @ m - d) ** 2) / w.sum()

    best = objective(fit.axis)
    assert np.sqrt(best) == pytest.approx(fit.rms, rel=1e-9)
    for _ in range(500):
        m = fit.axis + rng.normal(scale=rng.choice([1e-3, 1e-1, 1.0]), size=3)
        m /= np.linalg.norm(m)
        assert objective(m) >= best - 1e-15


def test_zero_weights_ignore_outliers(rng):
    nrm, t, m = _circle(rng, 1.1, n=20)
    bad = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    allp = np.vstack([nrm, bad])
    tt = np.concatenate([t, [t[-1] + 1, t[-1] + 2]])
    w = np.concatenate([np.ones(20), [0.0, 0.0]])
    fit = fit_plane(allp, times=tt, weights=w)
    assert fit.n == 20
    np.testing.assert_allclose(fit.axis, m, atol=1e-9)


@pytest.mark.parametrize("normals", [
    np.zeros((2, 3)),
    np.tile([0.0, 0.0, 1.0], (10, 1)),                        # all identical
    np.array([[1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0]]),       # collinear
    np.array([[1.0, 0, 0], [0, 1.0, 0], [np.nan, 0, 0]]),     # non-finite
    np.ones((4, 2)),                                          # wrong shape
])
def test_degenerate_input_raises(normals):
    with pytest.raises(ValueError):
        fit_plane(normals)


def test_bad_weights_and_times_raise():
    n = np.eye(3)
    with pytest.raises(ValueError):
        fit_plane(n, weights=[1, -1, 1])
    with pytest.raises(ValueError):
        fit_plane(n, weights=[1, 0, 1])
    with pytest.raises(ValueError):
        fit_plane(n, times=[0, 1])
    fit = fit_plane(n, times=[0, 1, 2])          # three points always define a plane
    assert fit.rms < 1e-12
    np.testing.assert_allclose(fit.axis, np.ones(3) / np.sqrt(3), atol=1e-12)
