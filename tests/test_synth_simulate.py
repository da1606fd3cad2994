"""The exact simulator against independent computations (docs/conventions.md §3, Theorem 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coinvision.physics.coin import US_HALF_DOLLAR, Coin
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import camera_motion
from coinvision.synth.simulate import G_MM_S2, TossParams, rotation_matrix, simulate

PSIS = [0.0, 0.3, 1.0, 1.48, math.pi / 2, 2.0, 2.9, math.pi]


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _unskew(m):
    return np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / 2.0


def _motions():
    for psi in PSIS:
        yield simulate(TossParams(psi=psi))
    yield simulate(TossParams(psi=1.2, start_tilt=0.4, start_tilt_azimuth=1.0, m_azimuth=2.5,
                              spin0=0.7, rev_s=31.0))
    yield simulate(TossParams(psi=0.8, m_hat=(0.3, -0.2, 0.9), heads_up=False))
    yield simulate(TossParams(psi=1.4, coin=Coin(12.0, 0.0, 5.0)))


@pytest.mark.parametrize("motion", list(_motions()))
def test_normal_keeps_angle_psi_with_m(motion, rng):
    t = rng.uniform(0.0, 0.6, 200)
    n = motion.normal(t)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-13)
    cos_psi = math.cos(motion.psi)
    assert np.max(np.abs(n @ motion.m_hat - cos_psi)) < 1e-12


@pytest.mark.parametrize("motion", list(_motions()))
def test_normal_turns_counter_clockwise_about_m_at_omega_n(motion, rng):
    t = np.sort(rng.uniform(0.0, 0.5, 50))
    n = motion.normal(t)
    if math.sin(motion.psi) < 1e-6:  # N ∥ M̂: the normal stays put
        assert np.allclose(n, motion.n0, atol=1e-12)
        return
    m = motion.m_hat
    # Independent: the angle of N's projection on the plane ⊥ M̂, signed about M̂.
    g1 = motion.n0 - np.dot(motion.n0, m) * m
    g1 /= np.linalg.norm(g1)
    g2 = np.cross(m, g1)
    ang = np.arctan2(n @ g2, n @ g1)
    resid = (ang - motion.omega_n * t) - (ang[0] - motion.omega_n * t[0])
    resid = (resid + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(resid)) < 1e-9
    # And dN/dt = ω_N M̂ × N by central differences.
    h = 1e-7
    dn = (motion.normal(t + h) - motion.normal(t - h)) / (2 * h)
    assert np.allclose(dn, motion.omega_n * np.cross(m, n), rtol=0, atol=1e-6 * motion.omega_n)


@pytest.mark.parametrize("motion", list(_motions()))
def test_angular_momentum_is_conserved_finite_difference(motion, rng):
    """I·Ω = M at all t, with Ω from a finite difference of Γ(t) (Γ̇ Γᵀ = [Ω]×)."""
    coin = motion.coin
    body_inertia = np.diag([coin.i1, coin.i1, coin.i3])
    for t in rng.uniform(0.0, 0.6, 20):
        h = 1e-6
        g = motion.rotation(t)
        gdot = (motion.rotation(t + h) - motion.rotation(t - h)) / (2 * h)
        omega = _unskew(gdot @ g.T)
        inertia = g @ body_inertia @ g.T
        m = motion.angular_momentum
        assert np.allclose(inertia @ omega, m, rtol=0, atol=1e-6 * np.linalg.norm(m))
        assert np.allclose(omega, motion.angular_velocity(t), rtol=0,
                           atol=1e-6 * motion.omega_n)


@pytest.mark.parametrize("psi", [0.4, 1.1, 1.48, 2.3])
def test_matches_numerical_integration_of_the_rigid_body(psi):
    """Γ(t) against solve_ivp of Γ̇ = [I⁻¹M]× Γ with I = Γ·diag(I₁, I₁, I₃)·Γᵀ."""
    motion = simulate(TossParams(psi=psi, rev_s=38.0, spin0=0.3, m_azimuth=0.9))
    coin = motion.coin
    inv_body = np.diag([1 / coin.i1, 1 / coin.i1, 1 / coin.i3])
    m = motion.angular_momentum

    def rhs(_t, y):
        g = y.reshape(3, 3)
        omega = g @ inv_body @ g.T @ m
        return (_skew(omega) @ g).ravel()

    period = 2 * math.pi / motion.omega_n
    sol = solve_ivp(rhs, (0.0, period), motion.gamma0.ravel(), method="DOP853",
                    rtol=1e-13, atol=1e-13, dense_output=True)
    for t in np.linspace(0.0, period, 7):
        assert np.allclose(sol.sol(t).reshape(3, 3), motion.rotation(t), atol=1e-9)
    # Theorem 4: after one revolution of N the body has turned about N by ΔA.
    g_end = sol.sol(period).reshape(3, 3)
    n0, e1 = motion.n0, motion.gamma0[:, 0]
    e1_end = g_end[:, 0]
    turn = math.atan2(np.dot(np.cross(e1, e1_end), n0), np.dot(e1, e1_end))
    expected = -2 * math.pi * coin.inertia_factor * math.cos(psi)
    wrapped = (expected + math.pi) % (2 * math.pi) - math.pi
    assert abs(turn - wrapped) < 1e-9
    # The closed form itself, exactly one period later.
    g_cf = motion.rotation(period)
    turn_cf = math.atan2(np.dot(np.cross(e1, g_cf[:, 0]), n0), np.dot(e1, g_cf[:, 0]))
    assert abs(turn_cf - wrapped) < 1e-9
    assert np.allclose(g_cf[:, 2], n0, atol=1e-12)


def test_berry_phase_of_the_half_dollar_is_about_minus_pi_cos_psi():
    factor = US_HALF_DOLLAR.inertia_factor
    assert factor == pytest.approx(0.49671, abs=5e-6)
    motion = simulate(TossParams(psi=1.0))
    assert motion.omega_pr / motion.omega_n == pytest.approx(factor * math.cos(1.0), rel=1e-12)


@pytest.mark.parametrize("psi", [0.5, 1.48, 2.4])
def test_alpha_falls_at_omega_pr(psi, rng):
    motion = simulate(TossParams(psi=psi, spin0=1.3))
    t = np.linspace(0.1, 0.3, 400)
    alpha = np.unwrap(motion.alpha(t))
    slope = np.polyfit(t, alpha, 1)[0]
    assert slope == pytest.approx(-motion.omega_pr, rel=1e-9, abs=1e-9)


def test_marker_point_moves_with_the_body():
    motion = simulate(TossParams(psi=1.3, spin0=0.4))
    pt = np.array([[0.75 * 15.3, 0.0, 1.075]])
    for t in (0.0, 0.12, 0.31):
        x = motion.points(pt, t)[0]
        g = motion.rotation(t)
        expected = motion.centre(t) + 0.75 * 15.3 * g[:, 0] + 1.075 * g[:, 2]
        assert np.allclose(x, expected, atol=1e-12)
    xs = motion.points(pt, np.array([0.0, 0.1]))
    assert xs.shape == (2, 1, 3)


def test_start_orientation_and_defaults():
    p = TossParams(psi=1.48)
    motion = simulate(p)
    assert np.allclose(motion.n0, [0.0, 1.0, 0.0])  # heads up
    assert motion.psi == pytest.approx(1.48, abs=1e-12)
    assert motion.phi == pytest.approx(1.48, abs=1e-12)  # no tilt: φ = ψ
    tails = simulate(TossParams(psi=1.48, heads_up=False))
    assert np.allclose(tails.n0, [0.0, -1.0, 0.0])
    tilted = simulate(TossParams(psi=1.0, start_tilt=0.3))
    assert math.acos(tilted.n0[1]) == pytest.approx(0.3, abs=1e-12)
    assert tilted.psi == pytest.approx(1.0, abs=1e-12)
    explicit = simulate(TossParams(psi=0.7, m_hat=(1.0, 1.0, 0.0)))
    assert np.allclose(explicit.m_hat, np.array([1, 1, 0]) / math.sqrt(2))
    assert explicit.psi == pytest.approx(0.7, abs=1e-12)


def test_flight_is_a_parabola_under_gravity_centred_on_the_apex():
    p = TossParams(n_frames=100, fps=600.0, velocity_mm_s=(150.0, 0.0, -40.0))
    motion = simulate(p)
    t = motion.clip_flight_times(p.clip_times)
    # Clip centred on the apex: the middle of the clip is the apex time.
    assert (t[0] + t[-1]) / 2 == pytest.approx(motion.t_apex, abs=1e-12)
    x = motion.centre(t)
    h = 1 / p.fps
    acc = (x[2:] - 2 * x[1:-1] + x[:-2]) / h**2
    assert np.allclose(acc, -G_MM_S2 * motion.up, atol=1e-6)
    vel = (x[2:] - x[:-2]) / (2 * h)
    assert np.allclose(vel, motion.velocity(t[1:-1]), atol=1e-6)
    # A 1/6 s clip moves the coin ~35 mm in height, spread evenly about the target point.
    drop = x[:, 1].max() - x[:, 1].min()
    assert 30.0 < drop < 40.0
    apex_height = motion.centre(motion.t_apex)[1]
    assert apex_height == pytest.approx(-x[:, 1].min(), abs=1e-9)
    assert apex_height >= x[:, 1].max()


@pytest.mark.parametrize("roll_deg", [0.0, 17.0, -90.0, 180.0])
def test_camera_roll_turns_up_counter_clockwise(roll_deg):
    roll = math.radians(roll_deg)
    cam = CameraParams(roll=roll)
    motion = camera_motion(TossParams(psi=1.2), cam)
    assert np.allclose(motion.up, [-math.sin(roll), math.cos(roll), 0.0], atol=1e-15)
    # The roll moves nothing physical: ψ and φ are unchanged.
    assert motion.psi == pytest.approx(1.2, abs=1e-12)
    assert motion.phi == pytest.approx(simulate(TossParams(psi=1.2)).phi, abs=1e-12)


def test_rotation_matrix_is_right_handed():
    r = rotation_matrix(np.array([0.0, 0.0, 1.0]), math.pi / 2)
    assert np.allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    rs = rotation_matrix(np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2]))
    assert rs.shape == (2, 3, 3)
    assert np.allclose(rs[0] @ rs[0].T, np.eye(3), atol=1e-15)
    assert np.allclose(np.linalg.det(rs), 1.0)


@pytest.mark.parametrize("bad", [dict(psi=-0.1), dict(psi=3.2), dict(fps=0.0), dict(fps=-5.0),
                                 dict(n_frames=0), dict(rev_s=0.0), dict(flight_time=0.0)])
def test_bad_params_are_rejected(bad):
    with pytest.raises(ValueError):
        TossParams(**bad)
