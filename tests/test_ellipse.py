"""Tests of the ellipse core (issue 2, item 2): conventions, conics, distances, fits, guards."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coinvision.geometry.ellipse import (
    Ellipse,
    EllipseFit,
    EllipseFitConfig,
    FitFailure,
    fit_ellipse,
    fit_ellipse_direct,
    fit_ellipse_ml,
)
from tests.tolerances import assert_within_se


def _theta_diff(t1: float, t2: float) -> float:
    """Smallest difference of two axis angles (mod π), rad."""
    d = (t1 - t2) % math.pi
    return min(d, math.pi - d)


def _brute_distance(ell: Ellipse, pts: np.ndarray, n: int = 200_001) -> np.ndarray:
    """Distance by dense sampling of the boundary, refined by golden-section on the best arc."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    best = np.empty(len(pts))
    for i, p in enumerate(pts):
        bd = ell.points(t=t)
        d = np.hypot(bd[:, 0] - p[0], bd[:, 1] - p[1])
        k = int(np.argmin(d))
        lo, hi = t[k] - 2 * math.pi / n, t[k] + 2 * math.pi / n
        g = (math.sqrt(5) - 1) / 2
        for _ in range(60):
            m1, m2 = hi - g * (hi - lo), lo + g * (hi - lo)
            d1 = np.hypot(*(ell.points(t=[m1])[0] - p))
            d2 = np.hypot(*(ell.points(t=[m2])[0] - p))
            if d1 < d2:
                hi = m2
            else:
                lo = m1
        best[i] = min(d[k], np.hypot(*(ell.points(t=[0.5 * (lo + hi)])[0] - p)))
    return best


# ------------------------------------------------------------------------------ conventions
@pytest.mark.parametrize("theta_deg", [0.0, 1e-9, 30.0, 45.0, 89.999, 90.0, 135.0, 179.0,
                                       180.0 - 1e-9, 180.0, 270.0, -30.0, 360.0 + 10.0])
def test_constructor_normalises_theta(theta_deg: float) -> None:
    th = math.radians(theta_deg)
    e = Ellipse(3.0, 4.0, 10.0, 5.0, th)
    assert 0.0 <= e.theta < math.pi
    assert _theta_diff(e.theta, th) < 1e-12
    # the same ellipse given with the axes swapped
    s = Ellipse(3.0, 4.0, 5.0, 10.0, th - math.pi / 2)
    assert (s.a, s.b) == (10.0, 5.0)
    assert 0.0 <= s.theta < math.pi
    assert _theta_diff(s.theta, th) < 1e-12
    np.testing.assert_allclose(np.sort(s.points(8), axis=0), np.sort(e.points(8), axis=0),
                               atol=1e-12)


def test_constructor_rejects_bad_values() -> None:
    for bad in [(0, 0, math.nan, 1, 0), (0, 0, 1, -1, 0), (0, 0, 0, 0, 0),
                (math.inf, 0, 1, 1, 0)]:
        with pytest.raises(ValueError):
            Ellipse(*bad)
    seg = Ellipse(0, 0, 2.0, 0.0, 0.5)  # an edge-on disk's truth is a segment
    assert seg.b == 0.0 and seg.a == 2.0


def test_points_follow_the_image_convention() -> None:
    # θ from +u toward +v: at θ = 90° the major axis points down the image (+v)
    e = Ellipse(10.0, 20.0, 5.0, 2.0, math.pi / 2)
    p = e.points(t=[0.0, math.pi / 2])
    np.testing.assert_allclose(p[0], [10.0, 25.0], atol=1e-12)
    np.testing.assert_allclose(p[1], [8.0, 20.0], atol=1e-12)
    assert e.area == pytest.approx(math.pi * 10.0)


def test_cv2_box_round_trip_and_cv2_agreement() -> None:
    import cv2  # a core dependency
    for th in np.radians([0.0, 20.0, 90.0, 120.0, 179.0]):
        e = Ellipse(200.0, 150.0, 60.0, 25.0, th)
        back = Ellipse.from_cv2_box(e.to_cv2_box())
        np.testing.assert_allclose(back.params, e.params, atol=1e-9)
        box = cv2.fitEllipse(e.points(200).astype(np.float32))
        got = Ellipse.from_cv2_box(box)
        assert abs(got.a - e.a) < 1e-3 * e.a and abs(got.b - e.b) < 1e-3 * e.a
        assert _theta_diff(got.theta, e.theta) < 1e-3


# -------------------------------------------------------------------------------- conics
ellipses = st.builds(
    lambda cx, cy, a, r, th: Ellipse(cx, cy, a, a * r, th),
    st.floats(-1e5, 1e5), st.floats(-1e5, 1e5), st.floats(2.0, 500.0),
    st.floats(0.02, 1.0), st.floats(0.0, math.pi, exclude_max=True))


near_ellipses = st.builds(
    lambda fx, fy, a, r, th: Ellipse(fx * a, fy * a, a, a * r, th),
    st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(0.5, 500.0),
    st.floats(0.02, 1.0), st.floats(0.0, math.pi, exclude_max=True))


@settings(max_examples=60, derandomize=True, deadline=None)
@given(near_ellipses)
def test_conic_round_trip(e: Ellipse) -> None:
    k = e.to_conic()
    assert k.shape == (6,)
    assert np.linalg.norm(k) == pytest.approx(1.0)
    assert k[0] + k[2] > 0
    # boundary points satisfy the conic; the centre is inside (negative)
    pts = e.points(16)
    u, v = pts[:, 0], pts[:, 1]
    terms = np.column_stack([k[0] * u * u, k[1] * u * v, k[2] * v * v, k[3] * u, k[4] * v,
                             np.full_like(u, k[5])])
    q, scale = terms.sum(axis=1), np.abs(terms).sum(axis=1)
    assert np.all(np.abs(q) <= 1e-12 * scale + 1e-15)
    back = Ellipse.from_conic(-3.7 * k)  # any scale and sign
    # conditioning of the conic → axes map: ~eps·((|c| + a)/b)² relative (thin ellipses,
    # off-centre); the fits avoid it by working in centred, scaled coordinates
    tol = 1e-13 * ((abs(e.cx) + abs(e.cy) + e.a) / e.b) ** 2
    assert abs(back.cx - e.cx) <= tol * e.a and abs(back.cy - e.cy) <= tol * e.a
    assert abs(back.a - e.a) <= tol * e.a and abs(back.b - e.b) <= tol * e.a
    if e.axis_ratio < 0.999:
        assert _theta_diff(back.theta, e.theta) <= tol * e.a / (e.a - e.b)


@pytest.mark.parametrize(("coeffs", "reason"), [
    ([1, 0, -1, 0, 0, -1], "hyperbola"),        # u² − v² = 1
    ([0, 0, 0, 1, 1, 1], "line"),
    ([1, 0, 0, 0, -1, 0], "parabola"),          # v = u²
    ([1, 2, 1, 0, 0, -1], "parabola"),          # (u + v)² = 1: degenerate parabola
    ([1, 0, 1, 0, 0, 1], "imaginary"),          # u² + v² = −1
    ([1, 0, 1, 0, 0, 0], "single point"),       # u² + v² = 0
    ([0, 0, 0, 0, 0, 0], "all zero"),
    ([1, 0, 1, 0, 0, math.nan], "not finite"),
])
def test_from_conic_rejects_non_ellipses(coeffs: list[float], reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        Ellipse.from_conic(np.array(coeffs, dtype=float))


# ----------------------------------------------------------------------------- distances
@pytest.mark.parametrize("ratio", [1.0, 0.5, 0.08, 0.02])
def test_distance_matches_brute_force(ratio: float, rng: np.random.Generator) -> None:
    e = Ellipse(1000.0, -500.0, 40.0, 40.0 * ratio, 0.7)
    t = rng.uniform(0, 2 * math.pi, 12)
    on = e.points(t=t)
    pts = np.vstack([
        on + rng.normal(0, 0.5, on.shape),           # near the boundary
        on + rng.normal(0, 20.0, on.shape),          # far, inside and out
        [[e.cx, e.cy], [e.cx + 0.9 * e.a * math.cos(0.7), e.cy + 0.9 * e.a * math.sin(0.7)]],
    ])
    d = e.distance(pts)
    ref = _brute_distance(e, pts)
    np.testing.assert_allclose(d, ref, rtol=0, atol=1e-9)
    sd = e.signed_distance(pts)
    u = pts - [e.cx, e.cy]
    c, s = math.cos(e.theta), math.sin(e.theta)
    xl, yl = c * u[:, 0] + s * u[:, 1], -s * u[:, 0] + c * u[:, 1]
    inside = (xl / e.a) ** 2 + (yl / e.b) ** 2 < 1
    assert np.all((sd < 0) == inside)
    feet = e.foot_points(pts)
    np.testing.assert_allclose(e.distance(feet), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.hypot(*(feet - pts).T), d, atol=1e-12)


# ---------------------------------------------------------------------------- exact fits
@settings(max_examples=40, derandomize=True, deadline=None)
@given(ellipses, st.sampled_from(["refined", "direct"]))
def test_noiseless_fit_is_exact(e: Ellipse, method: str) -> None:
    pts = e.points(60)
    fit = fit_ellipse(pts, method=method)
    assert isinstance(fit, EllipseFit), fit
    f = fit.ellipse
    tol = 1e-9 * e.a
    assert abs(f.cx - e.cx) <= tol and abs(f.cy - e.cy) <= tol
    assert abs(f.a - e.a) <= tol and abs(f.b - e.b) <= tol
    if e.axis_ratio < 0.999:
        assert _theta_diff(f.theta, e.theta) <= 1e-9 * e.a / (e.a - e.b)
    assert fit.rms <= 1e-9 * e.a
    assert fit.n_points == 60 and np.all(np.isfinite(fit.cov[:4, :4]))


@pytest.mark.parametrize("theta_deg", [0.0, 15.0, 45.0, 90.0, 120.0, 179.9, 180.0 - 1e-7])
@pytest.mark.parametrize("ratio", [1.0, 0.999, 0.5, 0.1])
def test_fit_theta_sweep(theta_deg: float, ratio: float, rng: np.random.Generator) -> None:
    e = Ellipse(321.0, 123.0, 50.0, 50.0 * ratio, math.radians(theta_deg))
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 200)) + rng.normal(0, 0.05, (200, 2))
    fit = fit_ellipse(pts)
    assert fit.method == "refined"
    f = fit.ellipse
    assert 0.0 <= f.theta < math.pi and f.a >= f.b > 0
    assert abs(f.a - e.a) < 0.05 and abs(f.b - e.b) < 0.05
    if ratio < 0.99:
        assert _theta_diff(f.theta, e.theta) < 0.01
    assert not np.any(np.isnan(fit.cov))
    assert math.isfinite(fit.se_axis_ratio)


def test_exact_circle_has_undetermined_theta() -> None:
    fit = fit_ellipse(Ellipse(10.0, 10.0, 30.0, 30.0, 0.0).points(50))
    assert fit and abs(fit.ellipse.a - 30.0) < 1e-9 and abs(fit.ellipse.b - 30.0) < 1e-9
    assert not np.any(np.isnan(fit.cov))


# ---------------------------------------------------------------------------------- guards
def _guard_cases() -> list[tuple[str, np.ndarray, str]]:
    e = Ellipse(50.0, 60.0, 20.0, 10.0, 0.3)
    ring = e.points(40)
    nan = ring.copy()
    nan[3, 1] = math.nan
    inf = ring.copy()
    inf[7, 0] = math.inf
    line = np.column_stack([np.arange(30.0), 2.0 * np.arange(30.0) + 1.0])
    dup = np.repeat(ring[:4], 50, axis=0)
    same = np.full((20, 2), 7.0)
    big = Ellipse(0.0, 0.0, 1e9, 1e9, 0.0)
    arc = big.points(t=np.linspace(-1e-8, 1e-8, 30))   # 20 px of a radius-1e9 circle
    return [("five points", ring[:5], "too few"), ("NaN", nan, "non-finite"),
            ("inf", inf, "non-finite"), ("collinear", line, "collinear"),
            ("four distinct points", dup, "distinct"), ("all the same", same, "coincide"),
            ("almost straight arc", arc, ""), ("wrong shape", ring.ravel(), "shape"),
            ("empty", np.empty((0, 2)), "too few")]


@pytest.mark.parametrize("fitter", [fit_ellipse, fit_ellipse_direct])
@pytest.mark.parametrize(("name", "pts", "reason"), _guard_cases(),
                         ids=[c[0] for c in _guard_cases()])
def test_guards(fitter, name: str, pts: np.ndarray, reason: str) -> None:
    fit = fitter(pts)
    assert isinstance(fit, FitFailure), (name, fit)
    assert not fit and fit.reason and reason in fit.reason


def test_guard_no_nan_on_random_junk(rng: np.random.Generator) -> None:
    for k in range(200):
        n = int(rng.integers(6, 40))
        pts = rng.normal(0, 1, (n, 2)) * rng.uniform(1e-3, 1e3) + rng.uniform(-1e4, 1e4, 2)
        if k % 3 == 0:
            pts[:, 1] = pts[:, 0] ** 2   # a parabola's points
        fit = fit_ellipse(pts)
        if fit:
            assert np.all(np.isfinite(fit.ellipse.params)) and math.isfinite(fit.rms)
            assert not np.any(np.isnan(fit.cov))
            assert fit.ellipse.a >= fit.ellipse.b > 0
        else:
            assert fit.reason


def test_refinement_failure_falls_back(rng: np.random.Generator) -> None:
    e = Ellipse(0.0, 0.0, 50.0, 4.0, 0.4)
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 300)) + rng.normal(0, 0.5, (300, 2))
    fit = fit_ellipse(pts, config=EllipseFitConfig(max_iter=1))
    assert fit and fit.method == "direct-fallback"
    assert fit.ellipse == fit_ellipse_direct(pts).ellipse
    with pytest.raises(ValueError, match="method"):
        fit_ellipse(pts, method="sampson")  # type: ignore[arg-type]


# ------------------------------------------------------------------------- ML reference
def test_ml_formulations_agree(rng: np.random.Generator) -> None:
    e = Ellipse(120.0, 90.0, 50.0, 4.0, 1.1)
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 300)) + rng.normal(0, 0.5, (300, 2))
    nested, full, ref = (fit_ellipse_ml(pts), fit_ellipse_ml(pts, formulation="full"),
                         fit_ellipse(pts))
    assert nested and full and ref
    se = np.sqrt(np.diag(ref.cov))
    # two scipy optimisers of one objective with finite-difference Jacobians (relative error
    # ~1e-7): each stationary point is off by ~1e-7·√n se ≈ 1e-5 se; another local minimum
    # (thin ellipses have them) is ≳ 0.1 se away and fails
    assert_within_se(full.ellipse.params, nested.ellipse.params, se, 1e-4, what="full vs nested")
    # at one minimum the costs differ at second order in that distance
    assert full.rms == pytest.approx(nested.rms, rel=1e-10)
    # the refinement stops once a step is below step_tol = 0.01 standard errors
    assert np.all(np.abs(ref.ellipse.params - nested.ellipse.params) <= 0.02 * se)
    assert ref.rms == pytest.approx(nested.rms, rel=1e-6)
