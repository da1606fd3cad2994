"""The precession model, ω_pr/ω_N and the Berry phase against a numerically integrated top."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coinvision.physics.coin import US_HALF_DOLLAR, Coin
from coinvision.physics.precession import (
    berry_phase,
    omega_ratio,
    precession_basis,
    precession_normals,
    psi_from_omega_ratio,
    tau_model,
)


def _integrate_top(coin: Coin, psi: float, omega_n: float, t: np.ndarray):
    """Euler's equations for a free symmetric top, body frame, with Γ' = Γ [Ω]×.

    The inertia tensor is built here from first principles (numerical integration over the
    cylinder), not from Coin.i1 / Coin.i3. Body starts at Γ(0) = identity; M makes angle ψ
    with the body's e₃ (the heads normal) and lies in the (e₁, e₃) plane.
    Returns (Γ(t) as (n, 3, 3), M in the lab frame).
    """
    rho, h, mass = coin.radius_mm * 1e-3, coin.thickness_mm * 1e-3, coin.mass_g * 1e-3
    # Gauss–Legendre over r ∈ [0, ρ], z ∈ [−h/2, h/2]; azimuthal averages of x² and z² by hand.
    xr, wr = np.polynomial.legendre.leggauss(20)
    r = 0.5 * rho * (xr + 1)
    wr = 0.5 * rho * wr
    xz, wz = np.polynomial.legendre.leggauss(20)
    z = 0.5 * h * xz
    wz = 0.5 * h * wz
    density = mass / (np.pi * rho**2 * h)
    rr, zz = np.meshgrid(r, z, indexing="ij")
    w = np.outer(wr, wz) * 2 * np.pi * rr * density          # volume element 2πr dr dz
    i3 = float(np.sum(w * rr**2))                             # ∫ (x² + y²) dm
    i1 = float(np.sum(w * (rr**2 / 2 + zz**2)))               # ∫ (y² + z²) dm, <y²> = r²/2
    inertia = np.array([i1, i1, i3])
    lmag = omega_n * i1
    l_body0 = lmag * np.array([np.sin(psi), 0.0, np.cos(psi)])

    def rhs(_t, y):
        om = y[:3]
        g = y[3:].reshape(3, 3)
        dom = np.cross(inertia * om, om) / inertia
        skew = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]])
        return np.concatenate([dom, (g @ skew).ravel()])

    y0 = np.concatenate([l_body0 / inertia, np.eye(3).ravel()])
    sol = solve_ivp(rhs, (t[0], t[-1]), y0, t_eval=t, method="DOP853", rtol=1e-12,
                    atol=1e-12)
    assert sol.success
    return sol.y[3:].T.reshape(-1, 3, 3), l_body0, (i1, i3)


def test_inertia_of_the_integrated_cylinder_matches_coin():
    _, _, (i1, i3) = _integrate_top(US_HALF_DOLLAR, 1.0, 10.0, np.array([0.0, 1e-3]))
    assert i1 == pytest.approx(US_HALF_DOLLAR.i1, rel=1e-12)
    assert i3 == pytest.approx(US_HALF_DOLLAR.i3, rel=1e-12)
    assert US_HALF_DOLLAR.inertia_factor == pytest.approx(0.49671, abs=5e-6)


@pytest.mark.parametrize("psi", [0.3, 1.0, 1.48, np.pi / 2, 2.2, 2.9])
def test_model_normals_and_berry_phase_match_the_integrated_top(psi):
    coin = US_HALF_DOLLAR
    omega_n = 2 * np.pi * 38.0
    period = 2 * np.pi / omega_n
    t = np.linspace(0.0, period, 201)
    gam, m_lab, _ = _integrate_top(coin, psi, omega_n, t)
    mhat = m_lab / np.linalg.norm(m_lab)
    n_true = gam[:, :, 2]
    # Theorem 1*: at t = 0 N = e₃, so with Ĝ₁ along e₃'s part ⟂ M̂ the phase is 0.
    n_model = precession_normals(t, axis=mhat, psi=psi, omega_n=omega_n, phase=0.0,
                                 ref=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(n_model, n_true, atol=1e-8)
    # Berry phase: the angle α, about N, from M̂'s projection on the coin's plane to a marker
    # (body e₁) changes at −ω_pr; after one revolution of N it has changed by ΔA.
    marker = gam[:, :, 0]
    proj = mhat[None, :] - (n_true @ mhat)[:, None] * n_true
    proj /= np.linalg.norm(proj, axis=1, keepdims=True)
    alpha = np.unwrap(np.arctan2(np.sum(n_true * np.cross(proj, marker), axis=1),
                                 np.sum(proj * marker, axis=1)))
    omega_pr = omega_ratio(psi, coin) * omega_n
    np.testing.assert_allclose(alpha - alpha[0], -omega_pr * t, atol=1e-8)
    assert alpha[-1] - alpha[0] == pytest.approx(berry_phase(psi, coin), abs=1e-8)


def test_omega_ratio_and_inverse():
    psi = np.linspace(0, np.pi, 19)
    r = omega_ratio(psi)
    np.testing.assert_allclose(r, 0.49671 * np.cos(psi), atol=5e-6)
    np.testing.assert_allclose(psi_from_omega_ratio(r), psi, atol=1e-7)
    assert psi_from_omega_ratio(omega_ratio(1.48)) == pytest.approx(1.48, abs=1e-12)
    thin = Coin(radius_mm=10, thickness_mm=0.0, mass_g=1)
    assert omega_ratio(0.0, thin) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        psi_from_omega_ratio(0.6)
    assert psi_from_omega_ratio(0.6, clip=True) == 0.0
    assert psi_from_omega_ratio(-0.6, clip=True) == pytest.approx(np.pi)


def test_berry_phase_values():
    assert berry_phase(np.pi / 2) == pytest.approx(0.0, abs=1e-15)
    assert berry_phase(0.0) == pytest.approx(-2 * np.pi * US_HALF_DOLLAR.inertia_factor)
    assert berry_phase(1.0) == pytest.approx(-np.pi * np.cos(1.0), rel=0.01)   # ≈ −π cos ψ


@pytest.mark.parametrize("axis", [(0, 0, 1), (0, 0, -1), (1, 0, 0), (0.3, -0.4, 0.5)])
def test_basis_right_handed_and_rotation_sense(axis, rng):
    g1, g2, m = precession_basis(np.array(axis, float))
    frame = np.stack([g1, g2, m], axis=1)
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-14)
    assert np.linalg.det(frame) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(g1, g2), m, atol=1e-14)
    psi, om, ph = 1.1, 200.0, 0.4
    t = np.linspace(0, 0.01, 7)
    h = 1e-7
    n = precession_normals(t, axis=axis, psi=psi, omega_n=om, phase=ph)
    dn = (precession_normals(t + h, axis=axis, psi=psi, omega_n=om, phase=ph)
          - precession_normals(t - h, axis=axis, psi=psi, omega_n=om, phase=ph)) / (2 * h)
    np.testing.assert_allclose(dn, om * np.cross(m, n), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(n @ m, np.cos(psi), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)


def test_basis_errors():
    with pytest.raises(ValueError):
        precession_basis(np.zeros(3))
    with pytest.raises(ValueError):
        precession_basis(np.array([0, 0, 1.0]), ref=np.array([0, 0, 2.0]))


@pytest.mark.parametrize("psi, phi", [(1.48, 1.3), (0.2, 2.9), (2.5, 0.7), (np.pi / 2, 0.0)])
def test_tau_model_is_n_dot_k(psi, phi, rng):
    axis = rng.normal(size=3)
    g1, g2, m = precession_basis(axis)
    chi = rng.uniform(0, 2 * np.pi)
    k = np.cos(phi) * m + np.sin(phi) * (np.cos(chi) * g1 + np.sin(chi) * g2)
    om, ph = 2 * np.pi * 37, 0.9
    t = np.linspace(0, 0.05, 301)
    tau = precession_normals(t, axis=axis, psi=psi, omega_n=om, phase=ph) @ k
    np.testing.assert_allclose(tau_model(t, psi, phi, om, ph - chi), tau, atol=1e-12)
