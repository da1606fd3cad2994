"""The ψ estimator registry and the pose-misfit interval term."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_normals_synth import make_toss

from coinvision.estimate import EstimateConfig, estimate_toss
from coinvision.estimate.methods import pose_misfit_se
from coinvision.estimate.registry import (
    PsiEstimate,
    estimator_names,
    register_estimator,
    unregister_estimator,
)
from coinvision.normals.model import axis_basis


def test_builtins_run_in_order():
    assert estimator_names()[:3] == ("plane", "model", "berry")
    with pytest.raises(ValueError, match="built-in"):
        unregister_estimator("plane")
    with pytest.raises(ValueError, match="psi_method"):
        EstimateConfig(psi_method="nonesuch")


def test_a_new_estimator_is_one_module_and_one_line(rng):
    """Registering a function is all it takes: it runs after the built-ins, sees them, is
    reported as psi_<name> and can be chosen as psi."""
    seen = {}

    @register_estimator("median_angle")
    def median_angle(x):
        seen["earlier"] = tuple(x.earlier)
        m = x.earlier["plane"].axis
        psi = float(np.median(np.arccos(np.clip(x.normals @ m, -1, 1))))
        return PsiEstimate(name="median_angle", psi=psi, ci95=(psi - 0.1, psi + 0.1), axis=m,
                           ok=True, warnings=("median_angle: a test estimator",))

    try:
        meas, truth = make_toss(rng, n_frames=60, gaps=False, n_outliers=0)
        est = estimate_toss(meas, truth.meta,
                            config=EstimateConfig(n_boot=100, psi_method="median_angle"))
        assert seen["earlier"] == ("plane", "model", "berry")
        assert est.psi_method == "median_angle"
        assert est.psi == est.estimates["median_angle"].psi
        assert abs(est.psi - truth.psi) < 0.01  # a median of per-frame angles on model data
        fields = est.summary_fields()
        assert fields["psi_median_angle"] == est.psi
        assert fields["psi_median_angle_ci95"] == [est.psi - 0.1, est.psi + 0.1]
        assert "median_angle: a test estimator" in est.warnings
        # the built-in fields are still there, in their place
        keys = list(fields)
        assert keys.index("psi_plane") < keys.index("psi_model") < keys.index("psi_berry")
    finally:
        unregister_estimator("median_angle")
    assert "median_angle" not in estimator_names()


def _cone(psi, omega, t, axis, dev):
    g1, g2 = axis_basis(axis)
    ph = omega * t
    ang = psi + dev
    return (np.cos(ang)[:, None] * axis + np.sin(ang)[:, None]
            * (np.cos(ph)[:, None] * g1 + np.sin(ph)[:, None] * g2))


def test_pose_misfit_se_is_the_spread_whatever_the_revolutions(rng):
    """Normals at angle ψ + δ_k from M̂, δ_k ~ N(0, σ²): the term is σ, on 2 revolutions as
    on 8 and on less than one (a bias the frames share averages down neither with frames
    nor with revolutions; checked against the σ put in, not the function's own steps)."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    sigma, psi = 0.002, 1.1
    for revs in (2.0, 8.0):
        t = np.linspace(0.0, 0.2, 400)
        omega = 2 * math.pi * revs / 0.2
        dev = rng.normal(0.0, sigma, len(t))
        nv = _cone(psi, omega, t, axis, dev)
        # σ from 400 deviations by the MAD: relative sd 1.17/√n = 0.058 (measured 0.058 over
        # 1000 draws), so 4 sd; σ/√revolutions (0.71σ, 0.35σ) lies ≥ 5 sd outside
        assert pose_misfit_se(nv, t, axis, psi) == pytest.approx(sigma, rel=0.23)
    t = np.linspace(0.0, 0.01, 50)  # a fifth of a revolution
    nv = _cone(psi, 2 * math.pi * 20.0, t, axis, rng.normal(0.0, sigma, 50))
    # MAD of 50 draws: relative sd 1.17/√50 = 0.165 (measured 0.164 over 1000 draws), 4 sd
    assert pose_misfit_se(nv, t, axis, psi) == pytest.approx(sigma, rel=0.66)


def test_pose_misfit_ignores_frames_on_the_mirror_cone(rng):
    """A third of the frames at π − ψ (wrong sign pattern) do not inflate the term."""
    axis = np.array([0.0, 0.0, 1.0])
    psi, sigma = 1.3, 0.001
    t = np.linspace(0.0, 0.15, 90)
    dev = rng.normal(0.0, sigma, 90)
    nv = _cone(psi, 2 * math.pi * 38.0, t, axis, dev)
    clean = pose_misfit_se(nv, t, axis, psi)
    flipped = nv.copy()
    flipped[::3, 2] *= -1  # these frames now sit at π − ψ from M̂
    assert pose_misfit_se(flipped, t, axis, psi) == pytest.approx(clean, rel=0.35)
    assert pose_misfit_se(flipped, t, axis, psi) < 0.1 * (math.pi - 2 * psi)


def test_t975_against_scipy():
    """The interval multiplier against scipy's Student t quantile (the expansion's stated
    accuracy: 0.004 at ν = 3, decreasing as 1/ν⁵)."""
    from scipy.special import stdtrit

    from coinvision.estimate.methods import Z95, t975, welch_dof

    # ν = 1, 2 have closed forms (tan(0.475π); √2·0.95/√(1 − 0.95²)),
    # exact to rounding; scipy's quantile is accurate to ~1e-11 relative (1.13 gives
    # 12.7062047362 at ν = 1 against tan(0.475π) = 12.7062047364)
    assert t975(1) == pytest.approx(math.tan(0.475 * math.pi), rel=1e-14)
    assert t975(2) == pytest.approx(0.95 * math.sqrt(2.0 / (1.0 - 0.95**2)), rel=1e-14)
    assert t975(1) == pytest.approx(stdtrit(1, 0.975), rel=1e-10)
    assert t975(2) == pytest.approx(stdtrit(2, 0.975), rel=1e-10)
    assert t975(3) == pytest.approx(stdtrit(3, 0.975), abs=0.004)
    for nu in (5, 8, 20, 100):
        assert t975(nu) == pytest.approx(stdtrit(nu, 0.975), abs=3e-4)
    assert t975(math.inf) == Z95 and t975(5.9) == t975(5)
    # Welch–Satterthwaite: one part alone keeps its dof; equal parts add theirs
    assert welch_dof((0.3, 4.0)) == pytest.approx(4.0)
    assert welch_dof((0.3, 4.0), (0.3, 4.0)) == pytest.approx(8.0)
    assert welch_dof((0.3, math.inf), (0.0, 2.0)) == math.inf
