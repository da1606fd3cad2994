"""ψ estimates and their intervals, φ, p, on synthetic tosses (truth from the precession model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_normals_synth import make_toss, rot

from coinvision.errors import AnalysisError
from coinvision.estimate import EstimateConfig, estimate_toss
from coinvision.estimate.methods import (
    berry_estimate,
    marker_angles,
    p_interval,
    plane_estimate,
    up_from_track,
)
from coinvision.normals import NormalsConfig
from coinvision.physics.coin import US_HALF_DOLLAR
from coinvision.physics.precession import precession_normals
from coinvision.physics.probability import p_same_side

FAST = EstimateConfig(n_boot=200)
PAPER_NORMALS = NormalsConfig(source="rim", model_thickness=False)
PAPER_EST = EstimateConfig(n_boot=200, psi_method="plane")


def _folded_err(est, truth):
    return abs(est.psi_folded - min(truth.psi, math.pi - truth.psi))


def _normal_err_deg(est, truth):
    return np.array([math.degrees(math.acos(min(1.0, float(n @ truth.normals[int(f)]))))
                     for f, n, u in zip(est.frames, est.normals, est.used) if u])


def test_acceptance_sweep_default_vs_paper2007(rng):
    """A unit test of the estimate stage on the precession model's own data (make_toss: normals
    from the model with the fit's own noise model; no README figure rests on it — those come
    from renders, tests/test_accuracy_renders.py). 20 seeded tosses (ψ ∈ [0.5, 1.57], 38 ± 6
    rev/s, 60–150 frames at 400–1000 fps, gaps, outliers): default median ≤ 0.005, max ≤
    0.015, coverage ≥ 90%, normals ≤ 0.5° median; the paper's pipeline is measurably worse."""
    errs, cover, nmed, errs_paper = [], [], [], []
    for _ in range(20):
        meas, truth = make_toss(rng)
        est = estimate_toss(meas, truth.meta, config=FAST)
        errs.append(_folded_err(est, truth))
        lo, hi = est.psi_ci95
        cover.append(lo <= truth.psi <= hi)
        nmed.append(np.median(_normal_err_deg(est, truth)))
        assert est.omega_n_rev_s == pytest.approx(truth.omega_n / (2 * math.pi), rel=1e-3)
        paper = estimate_toss(meas, truth.meta, config=PAPER_EST, signs="paper2007",
                              normals_config=PAPER_NORMALS)
        errs_paper.append(_folded_err(paper, truth))
    errs, errs_paper = np.array(errs), np.array(errs_paper)
    print(f"default: median {np.median(errs):.5f} max {errs.max():.5f} cover {np.mean(cover):.2f}"
          f" normals {np.median(nmed):.3f} deg; paper2007: median {np.median(errs_paper):.4f}"
          f" max {errs_paper.max():.4f}")
    assert np.median(errs) <= 0.005
    assert errs.max() <= 0.015
    assert np.mean(cover) >= 0.9
    assert np.median(nmed) <= 0.5
    assert np.median(errs_paper) > 5 * np.median(errs)


def test_berry_phase_recovers_psi(rng):
    """Wherever the toss shows the marker on enough open frames, the Berry phase is available
    and matches ψ. A toss whose heads face hardly turns toward the camera has no such frames
    (43 of 240 make_toss tosses, seeds 1-40): there it may be missing, so 4 of 6 tosses with
    it is not guaranteed (fails 7% of the time)."""
    n_b = 0
    for _ in range(6):
        meas, truth = make_toss(rng)
        est = estimate_toss(meas, truth.meta, config=FAST)
        # frames with the marker and the face open enough, by the truth, with a margin
        n_open = sum(m.marker_uv is not None
                     and truth.normals[m.frame][2] > FAST.berry_min_nz + 0.05 for m in meas)
        if n_open >= FAST.berry_min_frames + 4:
            assert est.psi_berry is not None
        if est.psi_berry is None:
            continue
        n_b += 1
        assert est.psi_berry == pytest.approx(truth.psi, abs=0.01)
        lo, hi = est.psi_berry_ci95
        assert lo - 0.002 <= truth.psi <= hi + 0.002
    assert n_b >= 2  # P(≥ 5 of 6 tosses without open marker frames) < 1e-3


def test_berry_estimate_noise_free_from_body_rotation():
    """α(t) from Γ(t) = Rot(M̂, ω_N t)·Γ₀·Rot(e₃, −ω_pr t) has slope −ω_pr exactly."""
    coin = US_HALF_DOLLAR
    for psi, m_hat in ((0.6, np.array([0.3, 0.5, 0.81])), (1.2, np.array([0.3, 0.5, 0.81])),
                       (1.57, np.array([0.6, 0.0, 0.3])), (2.2, np.array([0.1, -0.2, -0.8]))):
        m_hat = m_hat / np.linalg.norm(m_hat)
        omega = 2 * math.pi * 38
        omega_pr = coin.inertia_factor * math.cos(psi) * omega
        t = np.linspace(0, 0.1, 40)
        nv = precession_normals(t, axis=m_hat, psi=psi, omega_n=omega, phase=0.3)
        n0 = precession_normals(0.0, axis=m_hat, psi=psi, omega_n=omega, phase=0.3)[0]
        x0 = np.cross(n0, [1.0, 0, 0])
        x0 /= np.linalg.norm(x0)
        g0 = np.column_stack([x0, np.cross(n0, x0), n0])
        body = np.array([10.0, 3.0, 0.0])  # on the face plane through the face centre
        d = np.array([rot(m_hat, omega * tk) @ g0 @ rot(np.array([0, 0, 1.0]), -omega_pr * tk)
                      @ body for tk in t])
        vis = nv[:, 2] > 0.2
        assert vis.sum() >= 8
        uv = np.column_stack([d[:, 0], -d[:, 1]])
        alpha = marker_angles(nv[vis], uv[vis], np.zeros((vis.sum(), 2)), m_hat)
        b = berry_estimate(t[vis], alpha, omega_n=omega, se_omega_n=0.0,
                           inertia_factor=coin.inertia_factor, psi_hint=psi)
        assert b.omega_pr == pytest.approx(omega_pr, rel=1e-6, abs=1e-6)
        assert b.psi == pytest.approx(psi, abs=1e-6)


def test_small_psi_gives_p_one(rng):
    meas, truth = make_toss(rng, psi=0.45)
    est = estimate_toss(meas, truth.meta, config=FAST)
    assert _folded_err(est, truth) < 0.005
    assert est.p == 1.0
    assert est.p_ci95 == (1.0, 1.0)


def test_phi_and_p_psi_phi_match_truth(rng):
    """φ and p(ψ, φ) match the truth; where the warnings say the tilt is unresolved (no frame
    with a tilt cue: heads never faces the camera) they may be the −R_z image's, π − φ and
    1 − p(ψ, φ), the two together."""
    for _ in range(5):
        meas, truth = make_toss(rng)
        est = estimate_toss(meas, truth.meta, config=FAST)
        assert est.up_source == "track"
        # the up direction's angular precision is 1/z, z = ‖a‖/σ_a of the track's parabola
        up_z = up_from_track(np.array([m.t for m in meas]),
                             np.array([(m.rim.ellipse.cx, m.rim.ellipse.cy) for m in meas])).z
        err_up = math.acos(min(1.0, float(np.dot(est.up, truth.up))))
        assert err_up <= max(1e-3, 4.0 / up_z)
        phi, p = truth.phi, truth.p_psi_phi
        if any(w.startswith("sign resolution: tilt") for w in est.warnings) and \
                abs(est.phi - (math.pi - phi)) < abs(est.phi - phi):
            phi, p = math.pi - phi, 1.0 - p
        assert est.phi == pytest.approx(phi, abs=0.01)
        assert est.p_psi_phi == pytest.approx(p, abs=0.02)
        assert est.tau["A"] == pytest.approx(est.tau["A_expected"], abs=0.01)
        assert est.tau["B"] == pytest.approx(est.tau["B_expected"], abs=0.01)


def test_too_few_frames_raise_analysis_error(rng):
    meas, truth = make_toss(rng, n_frames=60, gaps=False, n_outliers=0)
    with pytest.raises(AnalysisError, match="too few usable frames"):
        estimate_toss(meas[:4], truth.meta, config=FAST)
    edge = make_toss(rng, axis=np.array([0.0, 1.0, 0.0]), psi=0.02, n_frames=60, gaps=False,
                     n_outliers=0)  # the normal stays within ~1° of the image plane
    with pytest.raises(AnalysisError, match="edge-on"):
        estimate_toss(edge[0], edge[1].meta, config=FAST)


def test_p_interval_is_the_image_of_the_psi_interval():
    grid_check = np.linspace(0, math.pi, 2001)
    for lo, hi in [(0.1, 0.5), (0.7, 0.9), (1.4, 1.6), (1.5, 1.52), (0.75, 0.8), (2.0, 2.5)]:
        inside = grid_check[(grid_check >= lo) & (grid_check <= hi)]
        vals = np.asarray(p_same_side(np.r_[lo, inside, hi]))
        p_lo, p_hi = p_interval((lo, hi))
        assert p_lo == pytest.approx(vals.min(), abs=1e-3)
        assert p_hi == pytest.approx(vals.max(), abs=1e-12)
    assert p_interval((1.4, 1.6))[0] == pytest.approx(0.5)


def test_up_direction_falls_back_on_a_short_track():
    up = up_from_track(np.arange(4) / 500, np.zeros((4, 2)))
    assert up.source == "default" and np.allclose(up.up, [0, 1, 0])
    t = np.arange(30) / 500
    roll = 0.2
    g = 60000.0  # px/s²; K = (sin r, cos r, 0), acceleration −g·K, image (a_u, a_v) = (X, −Y)
    uv = np.column_stack([10 - 0.5 * g * math.sin(roll) * t**2,
                          5 + 0.5 * g * math.cos(roll) * t**2])
    up = up_from_track(t, uv)
    assert up.source == "track"
    assert np.allclose(up.up, [math.sin(roll), math.cos(roll), 0], atol=1e-9)


def test_plane_bootstrap_is_seeded(rng):
    t = np.sort(rng.uniform(0, 0.1, 50))
    nv = precession_normals(t, axis=np.array([0, 0.6, 0.8]), psi=1.2, omega_n=240.0)
    nv += rng.normal(scale=0.003, size=nv.shape)
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    a = plane_estimate(nv, t, n_boot=100, seed=3)
    b = plane_estimate(nv, t, n_boot=100, seed=3)
    assert a.ci95 == b.ci95
    assert a.ci95[0] < 1.2 < a.ci95[1]
    assert a.psi == pytest.approx(1.2, abs=0.005)
