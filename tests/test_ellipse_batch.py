"""The batched orthogonal-distance refinement (the one refinement kernel, many sets per call)
against the scipy maximum-likelihood reference, and its fallbacks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse, fit_ellipse, fit_ellipse_cv2, fit_ellipse_ml
from coinvision.geometry.ellipse_batch import (
    complete_fits,
    evaluate_ellipses,
    refine_ellipses,
)


def _points(rng, a, ratio, theta, n, sigma, arc=2 * math.pi):
    cx, cy = rng.uniform(20, 200, 2)
    t = rng.uniform(0, arc, n)
    x, y = a * np.cos(t), a * ratio * np.sin(t)
    c, s = math.cos(theta), math.sin(theta)
    p = np.column_stack((cx + c * x - s * y, cy + s * x + c * y))
    return p + rng.normal(0, sigma, p.shape)


@pytest.fixture(scope="module")
def sets():
    rng = np.random.default_rng(7)
    out = []
    for ratio in (1.0, 0.995, 0.8, 0.5, 0.3, 0.15):
        for theta in (0.0, 0.4, 1.5, 2.9):
            for sigma in (0.02, 0.2):
                out.append(_points(rng, rng.uniform(12, 60), ratio, theta,
                                   int(rng.integers(40, 300)), sigma))
    return out


def test_same_optimum_as_scipy_least_squares(sets):
    # the reference: scipy.optimize.least_squares on the orthogonal distances, each from its
    # own foot-point solve (dense sampling + Newton), independent of the kernels; started
    # from the same AMS fit, so both descend into the same minimum
    starts = [fit_ellipse_cv2(p, method="ams").ellipse for p in sets]
    batch = refine_ellipses(sets, starts)
    for p, s0, got in zip(sets, starts, batch):
        ref = fit_ellipse_ml(p, start=s0)
        assert got and ref and got.method == "refined"
        se = np.sqrt(np.diag(ref.cov))
        e, r = got.ellipse, ref.ellipse
        # the refinement stops within 1e-2 standard errors of the optimum (step_tol); the
        # reference converges to ~1e-14
        assert np.all(np.abs(np.subtract(e.params, r.params)[:4]) <= 0.02 * se[:4] + 1e-9)
        # covariances agree to 2% of the standard errors' product (JᵀJ is taken at the last
        # iterate, within 1e-2 standard errors of the optimum)
        m = 5 if r.axis_ratio < 0.98 else 4
        if m == 5:
            assert abs(math.remainder(e.theta - r.theta, math.pi)) <= 0.02 * se[4] + 1e-9
        scale = np.outer(se[:m], se[:m])
        assert np.all(np.abs(got.cov[:m, :m] - ref.cov[:m, :m]) <= 0.02 * scale + 1e-14)
        # the sum of squares is stationary at the optimum: 1e-2 se away changes it by ~1e-4/n
        assert got.rms == pytest.approx(ref.rms, rel=1e-4)
        assert 0 <= e.theta < math.pi and e.a >= e.b > 0


def test_exact_circle_leaves_theta_free():
    t = np.linspace(0, 2 * math.pi, 90, endpoint=False)
    p = np.column_stack((50 + 20 * np.cos(t), 40 + 20 * np.sin(t)))
    (got,) = refine_ellipses([p], [Ellipse(50.2, 39.9, 20.3, 19.8, 0.3)])
    ref = fit_ellipse(p)
    assert got and got.cov[4, 4] == math.inf == ref.cov[4, 4]
    np.testing.assert_allclose(got.ellipse.params[:4], [50.0, 40.0, 20.0, 20.0], atol=1e-7)


def test_bad_start_and_tiny_sets_fall_back(rng):
    p = _points(rng, 30, 0.6, 0.7, 120, 0.05)
    few = p[:5]
    far = Ellipse(500.0, 500.0, 3.0, 1.0, 0.0)
    out = refine_ellipses([p, few, p], [fit_ellipse_cv2(p).ellipse, far, far])
    ref = fit_ellipse(p)
    assert out[0] and out[2]
    np.testing.assert_allclose(out[2].ellipse.params[:4], ref.ellipse.params[:4], atol=1e-5)
    assert not out[1]


def test_one_start_per_set():
    with pytest.raises(ValueError):
        refine_ellipses([np.zeros((10, 2))], [])


def test_evaluate_gives_the_algebraic_fit_its_uncertainty(sets):
    """The same ellipse as fit_ellipse_cv2, whose first-order (Sampson) rms and covariance
    agree with the exact ones to first order in distance / curvature radius."""
    refs = [fit_ellipse_cv2(p, method="ams") for p in sets]
    got = evaluate_ellipses(sets, [r.ellipse for r in refs], method="ams")
    for g, r in zip(got, refs):
        assert g and g.method == "ams"
        assert g.ellipse == r.ellipse
        if r.ellipse.b > 8 and r.rms < 0.05:       # near the curve: first order is exact
            assert g.rms == pytest.approx(r.rms, rel=0.02)
            se = np.sqrt(np.diag(r.cov))[:4]
            assert np.all(np.abs(g.cov[:4, :4] - r.cov[:4, :4]) <= 0.05 * np.outer(se, se))


def test_complete_fits_mixes_both(sets):
    starts = [fit_ellipse_cv2(p, method="ams").ellipse for p in sets[:6]]
    mixed = complete_fits(sets[:6], starts, ["ams"] * 6, [True, False] * 3)
    ref = refine_ellipses(sets[:6:2], starts[::2])
    ev = evaluate_ellipses(sets[1:6:2], starts[1::2], method="ams")
    for a, b in zip(mixed[::2], ref):
        np.testing.assert_allclose(a.ellipse.params, b.ellipse.params, atol=1e-12)
    for a, b in zip(mixed[1::2], ev):
        assert a.ellipse == b.ellipse and a.rms == pytest.approx(b.rms, rel=1e-12)
