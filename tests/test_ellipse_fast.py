"""Tests of the fast ellipse-fit machinery: foot points, Jacobians, the closed-form pieces.

Each piece is checked against an independent computation: foot points against a
derivative-free search of the boundary, Jacobians against finite differences of the
distances, the closed-form eigen/Cholesky steps against LAPACK, the Sampson shortcut against
the exact distances where first order holds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.geometry import ellipse as E
from coinvision.geometry.ellipse import (
    Ellipse,
    EllipseFitConfig,
    FitFailure,
    fit_ellipse,
    fit_ellipse_cv2,
    fit_ellipse_direct,
)
from tests.tolerances import assert_within_se, rounding


def _golden_distance(X: np.ndarray, Y: np.ndarray, a: float, b: float) -> np.ndarray:
    """Distance from first-quadrant points to x²/a² + y²/b² = 1 by dense sampling of the
    quarter arc and golden-section search on the best bracket (no derivatives)."""
    t = np.linspace(0.0, 0.5 * math.pi, 4001)
    d2 = (X[:, None] - a * np.cos(t)) ** 2 + (Y[:, None] - b * np.sin(t)) ** 2
    k = np.argmin(d2, axis=1)
    h = t[1] - t[0]
    lo, hi = np.maximum(t[k] - h, 0.0), np.minimum(t[k] + h, 0.5 * math.pi)

    def f(s: np.ndarray) -> np.ndarray:
        return (X - a * np.cos(s)) ** 2 + (Y - b * np.sin(s)) ** 2

    gr = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        m1, m2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
        left = f(m1) < f(m2)
        hi = np.where(left, m2, hi)
        lo = np.where(left, lo, m1)
    return np.sqrt(np.minimum(f(0.5 * (lo + hi)), d2.min(axis=1)))


@pytest.mark.parametrize("ratio", [0.5, 0.2, 0.08, 0.02])
def test_feet_near_the_cusp_match_a_derivative_free_search(ratio: float,
                                                            rng: np.random.Generator) -> None:
    a = 50.0
    b = a * ratio
    e2 = (a - b) * (a + b)
    # around the major vertex and the evolute's cusp (x = e²/a), inside and out, and random
    X = np.concatenate([rng.uniform(e2 / a - 1.0, a + 1.0, 150), rng.uniform(0.0, 60.0, 50)])
    Y = np.concatenate([np.abs(rng.normal(0.0, 0.5, 150)), rng.uniform(0.0, 2 * b, 50)])
    phi, c, s = E._feet_exact(X, Y, a, b, None)
    d = np.hypot(X - a * c, Y - b * s)
    np.testing.assert_allclose(d, _golden_distance(X, Y, a, b), rtol=0, atol=1e-9)
    assert np.all((phi >= 0.0) & (phi <= 0.5 * math.pi))
    np.testing.assert_allclose(c * c + s * s, 1.0, atol=1e-14)
    # warm-started from perturbed angles: the same feet
    _, c2, s2 = E._feet_exact(X, Y, a, b, np.clip(phi + rng.normal(0, 0.05, phi.size),
                                                   0.0, 0.5 * math.pi))
    np.testing.assert_allclose(np.hypot(X - a * c2, Y - b * s2), d, rtol=0, atol=1e-12)


@pytest.mark.parametrize("ratio", [0.7, 0.08])
def test_evaluator_gram_matches_finite_differences(ratio: float,
                                                   rng: np.random.Generator) -> None:
    e = Ellipse(0.3, -0.2, 1.4, 1.4 * ratio, 0.9)
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 80)) + rng.normal(0, 0.02, (80, 2))
    xy = np.ascontiguousarray(pts.T)
    p = e.params
    G, _, _ = E._Evaluator(xy).evaluate(p, None, exact=True)

    def sd(q: np.ndarray) -> np.ndarray:
        return Ellipse(*q).signed_distance(pts)

    r = sd(p)
    J = np.empty((5, r.size))
    for k in range(5):
        h = 1e-6
        dp = np.zeros(5)
        dp[k] = h
        J[k] = (sd(p + dp) - sd(p - dp)) / (2 * h)
    A = np.vstack([J, r])
    np.testing.assert_allclose(G, A @ A.T, rtol=1e-6, atol=1e-8 * np.abs(A @ A.T).max())


def test_sampson_gram_is_first_order_exact(rng: np.random.Generator) -> None:
    e = Ellipse(0.1, 0.2, 1.3, 0.6, 2.0)
    xy = np.ascontiguousarray(e.points(t=rng.uniform(0, 2 * math.pi, 60)).T)
    ex, _, _ = E._Evaluator(xy).evaluate(e.params, None, exact=True)
    sa = E._sampson_gram(xy, e.params)
    np.testing.assert_allclose(sa[:5, :5], ex[:5, :5], rtol=1e-10, atol=1e-12)
    assert abs(sa[5, 5]) < 1e-25 and abs(ex[5, 5]) < 1e-25
    # off the curve: the residual rows equal F/‖∇F‖ computed directly
    pts = xy.T + rng.normal(0, 0.05, xy.T.shape)
    xy2 = np.ascontiguousarray(pts.T)
    r, Jt = E._sampson_residuals_jacobian(xy2[0], xy2[1], e.params)
    c, s = math.cos(e.theta), math.sin(e.theta)
    du, dv = pts[:, 0] - e.cx, pts[:, 1] - e.cy
    xl, yl = c * du + s * dv, -s * du + c * dv
    F = (xl / e.a) ** 2 + (yl / e.b) ** 2 - 1.0
    # (F is a difference of O(1) terms: rounding ~1e-16 absolute)
    np.testing.assert_allclose(r, F / np.hypot(2 * xl / e.a ** 2, 2 * yl / e.b ** 2),
                               rtol=1e-12, atol=1e-14)
    A = np.vstack([Jt, r])
    np.testing.assert_allclose(E._sampson_gram(xy2, e.params), A @ A.T, rtol=1e-12,
                               atol=1e-14)


def test_direct_fit_exact_and_first_order_residuals(rng: np.random.Generator) -> None:
    e = Ellipse(310.0, 220.0, 50.0, 25.0, 0.4)
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 300)) + rng.normal(0, 0.5, (300, 2))
    fast, exact = fit_ellipse_direct(pts), fit_ellipse_direct(pts, exact=True)
    assert fast.ellipse == exact.ellipse
    d = exact.ellipse.distance(pts)
    assert exact.rms == pytest.approx(math.sqrt(np.mean(d * d)), rel=1e-12)
    # first order: curvature radius ≥ b²/a = 12.5 px ≫ 0.5 px
    assert fast.rms == pytest.approx(exact.rms, rel=0.02)
    se_f = np.sqrt(np.diag(fast.cov))
    se_e = np.sqrt(np.diag(exact.cov))
    np.testing.assert_allclose(se_f, se_e, rtol=0.05)
    assert fast.se_axis_ratio == pytest.approx(exact.se_axis_ratio, rel=0.05)


def test_largest_real_eigenpair_matches_lapack(rng: np.random.Generator) -> None:
    C1inv = np.array([[0.0, 0.0, 0.5], [0.0, -1.0, 0.0], [0.5, 0.0, 0.0]])
    for _ in range(200):
        R = rng.normal(size=(3, 3))
        M = C1inv @ (R @ R.T)           # the reduced Halir–Flusser matrix: real spectrum
        lam, v = E._largest_real_eigenpair(M)
        w, V = np.linalg.eig(M)
        k = int(np.argmax(w.real))
        assert lam == pytest.approx(w[k].real, rel=1e-9, abs=1e-12 * np.abs(M).max())
        ref = V[:, k].real / np.linalg.norm(V[:, k].real)
        assert min(np.linalg.norm(v - ref), np.linalg.norm(v + ref)) < 1e-8
        # the ellipse condition singles it out (Fitzgibbon: exactly one eigenvalue ≥ 0)
        assert 4 * v[0] * v[2] - v[1] ** 2 > 0


def test_damped_step_matches_lapack(rng: np.random.Generator) -> None:
    for _ in range(50):
        R = rng.normal(size=(5, 8))
        H = R @ R.T
        g = rng.normal(size=5)
        for lam in (0.0, 1e-3, 10.0):
            Hd = H + lam * np.diag(np.diag(H))
            got = E._damped_step(H.tolist(), g.tolist(), lam)
            np.testing.assert_allclose(got, -np.linalg.solve(Hd, g), rtol=1e-9, atol=1e-12)
            assert E._quad5(H.tolist(), got) == pytest.approx(float(np.dot(got, H @ got)))
    indefinite = np.diag([1.0, 1.0, -1.0, 1.0, 1.0])
    assert E._damped_step(indefinite.tolist(), [1.0] * 5, 0.0) is None


@pytest.mark.parametrize(("ratio", "t1"), [(0.08, 2 * math.pi), (0.5, math.pi)])
def test_joint_feet_iteration_agrees_with_nested(ratio: float, t1: float,
                                                 rng: np.random.Generator) -> None:
    e = Ellipse(150.0, 250.0, 50.0, 50.0 * ratio, 2.5)
    pts = e.points(t=rng.uniform(0, t1, 300)) + rng.normal(0, 0.5, (300, 2))
    nested = fit_ellipse(pts)
    joint = fit_ellipse(pts, config=EllipseFitConfig(max_joint_evaluations=16,
                                                     predict_stop=True))
    assert joint.method == nested.method == "refined"
    # both stop on a step ≤ step_tol = 0.01 se (fast linear rate): each within ~0.01 se of
    # the minimum. Thin noisy ellipses have other local minima ~0.2 se away (a seed that
    # lands one there fails: a real disagreement of the two paths, not rounding)
    se = np.sqrt(np.diag(joint.cov))
    assert_within_se(joint.ellipse.params, nested.ellipse.params, se, 0.02, what="joint")
    assert joint.rms == pytest.approx(nested.rms, rel=1e-6)
    d = joint.ellipse.distance(pts)           # rms is the exact orthogonal one
    assert joint.rms == pytest.approx(math.sqrt(np.mean(d * d)), rel=1e-6)


@pytest.mark.parametrize("ratio", [1.0, 0.5, 0.2, 0.08])
def test_fast_newton_feet_match_the_derivative_free_search(ratio: float,
                                                           rng: np.random.Generator) -> None:
    # points within a few px of the boundary (where the fits evaluate them), cold and warm
    a, b = 50.0, 50.0 * ratio
    t = rng.uniform(0.0, 0.5 * math.pi, 300)
    n = np.column_stack((b * np.cos(t), a * np.sin(t)))
    n /= np.linalg.norm(n, axis=1)[:, None]
    d0 = rng.normal(0.0, 1.0, 300)
    X = np.abs(a * np.cos(t) + d0 * n[:, 0])
    Y = np.abs(b * np.sin(t) + d0 * n[:, 1])
    fast = E._feet_newton(X, Y, a, b, None)
    assert fast is not None                     # the fast path is what the fits take
    phi, c, s = fast
    ref = _golden_distance(X, Y, a, b)
    np.testing.assert_allclose(np.hypot(X - a * c, Y - b * s), ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c * c + s * s, 1.0, atol=1e-14)
    phr, cr, sr = E._foot_quadrant(X, Y, a, b, None, 40, E._FOOT_TOL)[:3]
    # Newton stopped after a last step δ ≤ _FOOT_TOL_FAST is off by ≈ K·δ² (quadratic
    # convergence, K = |g''/2g'| at the root: large on thin ellipses); the reference's last
    # step is ≤ _FOOT_TOL (1e-8), so it is exact to rounding
    tol = _newton_k(X, Y, a, b, phr) * E._FOOT_TOL_FAST ** 2 + rounding(1.0)
    assert np.all(np.abs(c - cr) <= tol) and np.all(np.abs(s - sr) <= tol)
    warm = E._feet_newton(X, Y, a * 1.002, b * 0.998, phi)
    ref_w = E._feet_exact(X, Y, a * 1.002, b * 0.998, None)
    if ratio >= 0.2:                            # (thinner: a few may need the brackets)
        assert warm is not None
    if warm is not None:                        # both are fast Newton: twice the K·δ² bound
        tol_w = 2 * _newton_k(X, Y, a * 1.002, b * 0.998, ref_w[0]) * E._FOOT_TOL_FAST ** 2
        assert np.all(np.abs(warm[1] - ref_w[1]) <= tol_w + rounding(1.0))
        assert np.all(np.abs(warm[2] - ref_w[2]) <= tol_w + rounding(1.0))


def _newton_k(X: np.ndarray, Y: np.ndarray, a: float, b: float, phi: np.ndarray) -> np.ndarray:
    """K = |g''(φ) / 2g'(φ)| of the foot condition g(φ) = (e² cos φ − aX) sin φ + bY cos φ at
    the root φ: Newton's error after a step δ is ≈ K·δ²."""
    e2 = (a - b) * (a + b)
    g1 = e2 * np.cos(2 * phi) - a * X * np.cos(phi) - b * Y * np.sin(phi)
    g2 = -2 * e2 * np.sin(2 * phi) + a * X * np.sin(phi) - b * Y * np.cos(phi)
    return np.abs(g2) / (2 * np.abs(g1))


def test_fast_newton_feet_hand_hard_points_to_the_safeguarded_path() -> None:
    # inside the evolute near the cusp, Newton from a poor start needs the brackets: the fast
    # path must give up (None) rather than return an unconverged foot, and _feet_exact
    # must still be exact
    a, b = 50.0, 4.0
    X = np.array([a - b * b / a - 0.3, 20.0, 49.0])
    Y = np.array([1e-3, 0.1, 0.01])
    phi0 = np.array([1.5, 1.5, 1.5])
    fast = E._feet_newton(X, Y, a, b, phi0, n_iter=2)
    assert fast is None
    _, c, s = E._feet_exact(X, Y, a, b, phi0)
    np.testing.assert_allclose(np.hypot(X - a * c, Y - b * s), _golden_distance(X, Y, a, b),
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize(("ratio", "t1"), [(0.08, 2 * math.pi), (0.5, math.pi),
                                           (0.5, 2 * math.pi)])
def test_ams_start_reaches_the_same_optimum(ratio: float, t1: float,
                                            rng: np.random.Generator) -> None:
    for th in (0.0, 0.7, 0.5 * math.pi, 2.5, math.pi - 1e-6):
        e = Ellipse(150.0, 250.0, 50.0, 50.0 * ratio, th)
        pts = e.points(t=rng.uniform(0, t1, 300)) + rng.normal(0, 0.5, (300, 2))
        ams = fit_ellipse(pts)
        direct = fit_ellipse(pts, config=EllipseFitConfig(ams_start=False))
        assert ams.method == direct.method == "refined"
        # both stop within ~0.01 se of a minimum (step_tol); θ compared modulo π. (As above:
        # from a different start a thin ellipse can reach another local minimum, 0.3 se off)
        se = np.sqrt(np.diag(direct.cov))
        d = ams.ellipse.params - direct.ellipse.params
        d[4] = math.remainder(d[4], math.pi)
        assert_within_se(d, 0.0, se, 0.03, what=f"θ = {th}")
        assert ams.rms == pytest.approx(direct.rms, rel=1e-6)
        # the start itself: a ≥ b, θ ∈ [0, π), near the truth (docs/conventions.md §1 normalisation)
        pr = E._prepare(pts, E.DEFAULT_CONFIG)
        st = E._ams_normalised(pr)
        assert st is not None and st[2] >= st[3] > 0 and 0.0 <= st[4] < math.pi
        assert abs(math.remainder(st[4] - th, math.pi)) < 0.05


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 89.99, 90.0, 135.0, 179.99])
@pytest.mark.parametrize("ratio", [0.999, 0.5, 0.1])
def test_cv2_direct_fit_equals_ours(theta_deg: float, ratio: float,
                                    rng: np.random.Generator) -> None:
    # OpenCV's Fitzgibbon fit, normalised at the boundary, is our direct fit up to float32
    e = Ellipse(301.0, 222.0, 40.0, 40.0 * ratio, math.radians(theta_deg))
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 150)) + rng.normal(0, 0.3, (150, 2))
    ours, cv = fit_ellipse_direct(pts), fit_ellipse_cv2(pts)
    assert cv.method == "direct" and 0.0 <= cv.ellipse.theta < math.pi
    d = cv.ellipse.params - ours.ellipse.params
    d[4] = math.remainder(d[4], math.pi) * (ours.ellipse.a - ours.ellipse.b)  # px moved
    assert np.all(np.abs(d) <= 2e-4), d
    assert cv.rms == pytest.approx(ours.rms, rel=1e-4)
    se_o, se_c = np.sqrt(np.diag(ours.cov)), np.sqrt(np.diag(cv.cov))
    np.testing.assert_allclose(se_c[:4], se_o[:4], rtol=1e-3)
    if ratio < 0.99:
        assert se_c[4] == pytest.approx(se_o[4], rel=1e-3)


def test_cv2_ams_fit_and_guards(rng: np.random.Generator) -> None:
    e = Ellipse(150.0, 250.0, 50.0, 4.0, 2.5)
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 300)) + rng.normal(0, 0.5, (300, 2))
    ams, ref = fit_ellipse_cv2(pts, method="ams"), fit_ellipse(pts)
    assert ams.method == "ams"
    # near edge-on the AMS fit stays unbiased (Fitzgibbon's is not: docs/conventions.md §6)
    se = ref.se_axis_ratio
    assert abs(ams.ellipse.axis_ratio - e.axis_ratio) <= 4.0 * se
    assert abs(ams.ellipse.axis_ratio - ref.ellipse.axis_ratio) <= 4.0 * se
    # its first-order rms and covariance are those of the first-order distances there
    r = np.asarray(ams.ellipse.distance(pts))
    assert ams.rms >= 0.9 * math.sqrt(np.mean(r * r))
    line = np.column_stack([np.arange(30.0), 2.0 * np.arange(30.0) + 1.0])
    dup = np.repeat(pts[:4], 50, axis=0)
    for bad, why in ((line, "collinear"), (pts[:5], "too few"), (dup, "distinct")):
        f = fit_ellipse_cv2(bad)
        assert isinstance(f, FitFailure) and why in f.reason
    with pytest.raises(ValueError, match="method"):
        fit_ellipse_cv2(pts, method="refined")  # type: ignore[arg-type]
