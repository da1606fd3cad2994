"""Outcomes from the exact motion: synth.outcome and the study simulator's vectorised τ,
against brute-force integration of the rigid body's equations of motion."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coinvision.cli import main
from coinvision.study.simulate import tau_at
from coinvision.synth.outcome import face_up, tau, toss_outcome
from coinvision.synth.simulate import TossParams, simulate


def _integrated_normals(motion, times):
    """N(t) by integrating Euler's equations (body frame) and Γ̇ = Γ·[ω_body]× with
    scipy's DOP853: an independent computation of the torque-free motion."""
    i1, i3 = motion.coin.i1, motion.coin.i3
    inertia = np.array([i1, i1, i3])
    g0 = motion.gamma0
    w_body0 = g0.T @ motion.angular_velocity(0.0)

    def rhs(_t, y):
        w = y[:3]
        g = y[3:].reshape(3, 3)
        dw = np.cross(inertia * w, w) / inertia
        wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.concatenate([dw, (g @ wx).ravel()])

    sol = solve_ivp(rhs, (0.0, float(times[-1])), np.concatenate([w_body0, g0.ravel()]),
                    t_eval=times, method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    return sol.y[3:].T.reshape(-1, 3, 3)[:, :, 2]


@pytest.mark.parametrize("psi,heads_up,tilt", [(1.48, True, 0.0), (1.2, False, 0.1),
                                               (0.9, True, 0.3)])
def test_tau_matches_integration(psi, heads_up, tilt):
    motion = simulate(TossParams(psi=psi, rev_s=38.0, heads_up=heads_up, start_tilt=tilt,
                                 m_azimuth=0.7))
    times = np.linspace(0.0, 0.55, 400)
    n_int = _integrated_normals(motion, times)
    tau_int = n_int @ motion.up
    tau_cf = tau(motion, times)
    # ~21 revolutions integrated at rtol 1e-11: agreement to 1e-7 is far inside the
    # integrator's error and far below any |tau| that decides a face
    assert np.max(np.abs(tau_cf - tau_int)) < 1e-7
    decided = np.abs(tau_int) > 1e-6
    assert np.all(face_up(tau_cf)[decided] == face_up(tau_int)[decided])
    # the study simulator's vectorised closed form agrees as well
    n0 = np.tile(motion.n0, (times.size, 1))
    m = np.tile(motion.m_hat, (times.size, 1))
    tau_vec = tau_at(np.full(times.size, motion.psi), n0, m, motion.omega_n * times, motion.up)
    assert np.max(np.abs(tau_vec - tau_int)) < 1e-7


def test_outcome_faces_and_rate():
    # over many catch times the fraction landing as started approaches p(psi) (Theorem 2)
    from coinvision.physics.probability import p_same_side

    motion = simulate(TossParams(psi=1.3, rev_s=38.0))
    out = toss_outcome(motion, 0.5)
    assert out.start_face == "heads" and out.tau_release == pytest.approx(1.0)
    assert out.landed_face == face_up(out.tau_catch)
    ts = 0.4 + np.arange(80000) / 80000 * 8 / 38.0  # exactly 8 turns of N, sampled evenly
    same = np.mean(tau(motion, ts) > 0)
    # whole turns of a uniform grid: the fraction is exact up to one sample in 10^4 per turn
    assert same == pytest.approx(p_same_side(1.3), abs=2e-4)
    with pytest.raises(ValueError):
        toss_outcome(motion, -1.0)


def test_render_catch_time_writes_faces(tmp_path):
    out = tmp_path / "t"
    rc = main(["render", str(out), "--catch-time", "0.1", "--frames", "5", "--size", "96x72",
               "--supersample", "1", "--tails-up", "--thrower", "ann", "-q"])
    assert rc == 0
    meta = json.loads((out / "toss.json").read_text())
    truth = json.loads((out / "truth.json").read_text())
    motion = simulate(TossParams(psi=1.48, rev_s=38.0, m_azimuth=math.radians(math.degrees(0.5)),
                                 heads_up=False, flight_time=0.1, n_frames=5))
    expected = toss_outcome(motion, 0.1)
    assert meta["start_face"] == "tails" == truth["outcome"]["start_face"]
    assert meta["landed_face"] == expected.landed_face == truth["outcome"]["landed_face"]
    assert meta["thrower"] == "ann"
    assert main(["render", str(tmp_path / "u"), "--catch-time", "0", "-q"]) == 2
