"""The study statistics (coinvision.study.stats) against independent computations, and the
study simulator (coinvision.study.simulate) against the exact motion and its own truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from coinvision.physics.probability import p_same_side
from coinvision.study import stats
from coinvision.study.simulate import StudyDesign, simulate_study
from coinvision.synth.outcome import tau
from coinvision.synth.simulate import TossParams, simulate


def test_clopper_pearson_and_wilson():
    # Clopper-Pearson: the ends are where the binomial tail probabilities equal 2.5%
    lo, hi = stats.clopper_pearson(7, 20)
    assert sps.binom.sf(6, 20, lo) == pytest.approx(0.025, rel=1e-6)
    assert sps.binom.cdf(7, 20, hi) == pytest.approx(0.025, rel=1e-6)
    assert stats.clopper_pearson(0, 5)[0] == 0.0 and stats.clopper_pearson(5, 5)[1] == 1.0
    # Wilson: the ends solve |r - q| = z sqrt(q (1 - q) / n)
    lo, hi = stats.wilson(7, 20)
    z = sps.norm.ppf(0.975)
    for q in (lo, hi):
        assert abs(0.35 - q) == pytest.approx(z * math.sqrt(q * (1 - q) / 20), rel=1e-9)
    with pytest.raises(ValueError):
        stats.clopper_pearson(3, 2)


def test_cluster_mean_matches_by_hand():
    x = np.array([1.0, 2.0, 3.0, 10.0, 11.0, 5.0])
    g = np.array(["a", "a", "b", "b", "c", "c"])
    r = stats.cluster_mean(x, g)
    mean = x.mean()
    s = np.array([3.0, 13.0, 16.0]) - 2 * mean
    se = math.sqrt(3 / 2 * np.sum(s**2)) / 6
    assert r.mean == pytest.approx(mean) and r.se == pytest.approx(se)
    q = sps.t.ppf(0.975, 2)
    assert r.ci95 == pytest.approx((mean - q * se, mean + q * se))
    one = stats.cluster_mean(x, np.zeros(6))
    assert one.ci95 is None and math.isnan(one.se)


def test_random_effects_normal_balanced_anova():
    # balanced one-way layout: REML equals the ANOVA (method of moments) estimates when
    # the between mean square exceeds the within one
    rng = np.random.default_rng(3)
    j, n = 30, 12
    b = 0.02 * rng.standard_normal(j)
    x = 0.51 + np.repeat(b, n) + 0.01 * rng.standard_normal(j * n)
    g = np.repeat(np.arange(j), n)
    fit = stats.random_effects_normal(x, g)
    means = x.reshape(j, n).mean(axis=1)
    msw = np.sum((x.reshape(j, n) - means[:, None]) ** 2) / (j * (n - 1))
    msb = n * np.var(means, ddof=1)
    assert fit.sd_within == pytest.approx(math.sqrt(msw), rel=1e-4)
    assert fit.sd_between == pytest.approx(math.sqrt((msb - msw) / n), rel=1e-4)
    lo, hi = fit.sd_between_ci95
    assert lo < fit.sd_between < hi and fit.lr_test_p < 1e-6


def test_random_effects_logit_normal_against_direct_integration():
    # the fit maximises the likelihood computed by another quadrature; a large between-
    # thrower sd is recovered
    rng = np.random.default_rng(5)
    j, n = 60, 400
    u = 0.4 * rng.standard_normal(j)
    k = rng.binomial(n, 1 / (1 + np.exp(-(0.1 + u))))
    fit = stats.random_effects_logit_normal(k, np.full(j, n))
    # sd of the estimate ~ 0.4/sqrt(2 j) ~ 0.04 plus binomial noise: 25% is > 2.5 sd
    assert fit.sd_between == pytest.approx(0.4, rel=0.25)
    z = np.linspace(-9, 9, 6001)  # a plain trapezoid rule on a fine grid, vectorised

    def ll(beta, tau):
        r = 1 / (1 + np.exp(-(beta + tau * z)))
        f = sps.binom.pmf(k[:, None], n, r[None, :]) * sps.norm.pdf(z)[None, :]
        return float(np.sum(np.log(np.trapezoid(f, z, axis=1))))

    best = ll(fit.mean, fit.sd_between)
    assert best >= ll(fit.mean + 0.02, fit.sd_between) - 1e-6
    assert best >= ll(fit.mean, fit.sd_between * 1.1) - 1e-6
    assert best >= ll(fit.mean, fit.sd_between * 0.9) - 1e-6
    none = stats.random_effects_logit_normal(np.full(20, 100), np.full(20, 200))
    assert none.sd_between == 0.0 and none.lr_test_p == 1.0


def test_compare_predicted_observed_by_hand():
    p = np.array([0.5, 0.6, 0.5, 0.7])
    y = np.array([1.0, 1.0, 0.0, 1.0])
    g = np.array(["a", "a", "b", "b"])
    r = stats.compare_predicted_observed(p, y, g)
    d = np.array([1 - 0.5 + 1 - 0.6, 0 - 0.5 + 1 - 0.7])
    z = (3 - 2.3) / math.sqrt(2 * np.sum(d**2))
    assert r.z == pytest.approx(z)
    assert r.p_value == pytest.approx(2 * sps.t.sf(abs(z), 1))
    assert r.z_binomial == pytest.approx(0.7 / math.sqrt(0.25 + 0.24 + 0.25 + 0.21))


def test_simulator_faces():
    s = simulate_study(StudyDesign(n_throwers=2, tosses_per_thrower=40,
                                   start_tilt_sd_deg=5.0), seed=2)
    assert s.thrower.size == 80 and set(s.thrower) == {"T01", "T02"}
    # landed = start exactly where same_side (the tau values are checked below)
    same = s.same_side == 1
    assert np.all((s.landed_face == s.start_face) == same)


def test_simulator_rate_matches_truth_and_is_fast():
    import time

    design = StudyDesign(n_throwers=40, tosses_per_thrower=500)
    t0 = time.perf_counter()
    s = simulate_study(design, seed=11)
    elapsed = time.perf_counter() - t0
    assert elapsed < 5.0  # 20,000 tosses, vectorised (typically ~0.3 s)
    n = s.same_side.size
    # the exact-motion outcomes have the probability p_true: mean within 4 binomial sd
    assert s.same_side.mean() == pytest.approx(s.p_true.mean(), abs=4 * 0.5 / math.sqrt(n))
    # thrower means of p(psi) and the population truth agree with the draws
    assert np.mean(s.p_predicted) == pytest.approx(s.population_mean_p, abs=0.002)
    # the planted bias moves the rate by the bias
    sb = simulate_study(StudyDesign(**{**design.__dict__, "bias": 0.05}), seed=11)
    assert sb.same_side.mean() - s.p_true.mean() == pytest.approx(0.05, abs=0.015)


def test_simulator_tau_agrees_with_rigid_motion():
    # the simulator's vectorised tau against synth.simulate's RigidMotion for tosses built
    # with the same start normal and angular momentum
    from coinvision.study.simulate import tau_at

    rng = np.random.default_rng(1)
    for _ in range(5):
        psi = rng.uniform(0.3, 2.8)
        motion = simulate(TossParams(psi=psi, m_azimuth=rng.uniform(0, 6.28),
                                     heads_up=bool(rng.integers(2)),
                                     start_tilt=rng.uniform(0, 0.3)))
        t = rng.uniform(0.0, 0.6, 50)
        want = tau(motion, t)
        got = tau_at(np.full(50, motion.psi), np.tile(motion.n0, (50, 1)),
                     np.tile(motion.m_hat, (50, 1)), motion.omega_n * t, motion.up)
        assert np.max(np.abs(got - want)) < 1e-12


def test_small_study_checks():
    # a reduced version of pipelines/studies/study_sim.py (6 replications of 12 x 100):
    # the pooled interval covers the truth most of the time and the planted bias is seen
    from coinvision.study.analysis import analyse_arrays

    design = StudyDesign(n_throwers=12, tosses_per_thrower=100)
    covered, reject_bias = 0, 0
    for seed in range(6):
        s = simulate_study(design, seed=seed)
        a = analyse_arrays(s.thrower, s.p_predicted, s.same_side)
        lo, hi = a["pooled"]["p_predicted"]["ci95"]
        covered += lo <= s.population_mean_p <= hi
        sb = simulate_study(StudyDesign(**{**design.__dict__, "bias": 0.1}), seed=seed)
        ab = analyse_arrays(sb.thrower, sb.p_predicted, sb.same_side)
        reject_bias += ab["test"]["p_value"] < 0.05
    # Binomial(6, 0.95): P(covered <= 3) ~ 0.002; bias 0.1 on 1200 tosses is ~7 sd
    assert covered >= 4
    assert reject_bias == 6
    assert p_same_side(1.446) < s.population_mean_p  # p is convex: E p(psi) > p(E psi)
