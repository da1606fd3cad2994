"""Tests of the compiled ellipse kernels and the closed-form pieces.

Each piece is checked against an independent computation: the one foot-point kernel against a
derivative-free search of the boundary, the refinement kernel's Gram matrix against finite
differences of the distances, its 5×5 solve against LAPACK, the closed-form eigen step
against LAPACK, the Sampson shortcut against the exact distances where first order holds;
the kernels' source run as plain Python (``NUMBA_DISABLE_JIT=1``) against the compiled run.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coinvision.geometry import ellipse as E
from coinvision.geometry import ellipse_kernels as K
from coinvision.geometry.ellipse import (
    Ellipse,
    EllipseFitConfig,
    FitFailure,
    fit_ellipse,
    fit_ellipse_cv2,
    fit_ellipse_direct,
)
from tests.tolerances import assert_within_se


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


def _feet1(X: np.ndarray, Y: np.ndarray, a: float, b: float,
           phi0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The foot kernel point by point (cold start, or warm from `phi0`)."""
    p0 = np.full(X.size, math.nan) if phi0 is None else phi0
    out = np.array([E._foot(float(x), float(y), a, b, float(q)) for x, y, q in zip(X, Y, p0)])
    return out[:, 0], out[:, 1], out[:, 2]


@pytest.mark.parametrize("ratio", [0.5, 0.2, 0.08, 0.02])
def test_feet_near_the_cusp_match_a_derivative_free_search(ratio: float,
                                                            rng: np.random.Generator) -> None:
    a = 50.0
    b = a * ratio
    e2 = (a - b) * (a + b)
    # around the major vertex and the evolute's cusp (x = e²/a), inside and out, and random
    X = np.concatenate([rng.uniform(e2 / a - 1.0, a + 1.0, 150), rng.uniform(0.0, 60.0, 50)])
    Y = np.concatenate([np.abs(rng.normal(0.0, 0.5, 150)), rng.uniform(0.0, 2 * b, 50)])
    phi, c, s = _feet1(X, Y, a, b)
    d = np.hypot(X - a * c, Y - b * s)
    # (the search's error: golden section to ~1e-17 rad, where the distance is stationary)
    np.testing.assert_allclose(d, _golden_distance(X, Y, a, b), rtol=0, atol=1e-9)
    assert np.all((phi >= 0.0) & (phi <= 0.5 * math.pi))
    np.testing.assert_allclose(c * c + s * s, 1.0, atol=1e-14)
    # warm-started from perturbed angles, and from the worst warm starts (the ends of
    # [0, π/2]): the same feet, to rounding
    for phi0 in (np.clip(phi + rng.normal(0, 0.05, phi.size), 0.0, 0.5 * math.pi),
                 np.zeros(phi.size), np.full(phi.size, 0.5 * math.pi)):
        _, c2, s2 = _feet1(X, Y, a, b, phi0)
        np.testing.assert_allclose(np.hypot(X - a * c2, Y - b * s2), d, rtol=0, atol=1e-12)


def test_feet_kernel_batched_over_ellipses_against_dense_search(rng: np.random.Generator
                                                                ) -> None:
    # one call, each point with its own ellipse (b > a too, as inside an iteration), all four
    # quadrants, points on the axes and at the centre, near the curve and far from it
    n = 300
    a = rng.uniform(5.0, 40.0, n)
    b = a * rng.choice([1.0, 0.7, 0.2, 0.05, 1.6], n)
    t = rng.uniform(0, 2 * math.pi, n)
    d = rng.choice([0.0, 0.3, -0.3, 5.0, -0.9], n) * np.minimum(a, b)
    nx, ny = b * np.cos(t), a * np.sin(t)
    nn = np.hypot(nx, ny)
    xl = a * np.cos(t) + d * nx / nn
    yl = b * np.sin(t) + d * ny / nn
    xl[:10] = 0.0
    yl[10:20] = 0.0
    xl[20:25] = yl[20:25] = 0.0
    c, s = E._feet(xl, yl, a, b)
    np.testing.assert_allclose(c * c + s * s, 1.0, atol=1e-14)
    got = np.hypot(a * c - xl, b * s - yl)
    grid = np.linspace(0, 2 * math.pi, 400001)
    cg, sg = np.cos(grid), np.sin(grid)
    for i in range(n):
        best = float(np.hypot(a[i] * cg - xl[i], b[i] * sg - yl[i]).min())
        # never farther than the best of the dense search (grid step 1.6e-5 rad) …
        assert got[i] <= best + 1e-9
        # … nor nearer than the grid allows (triangle inequality: the grid's nearest point is
        # within max(a, b)·h/2 of the true foot, h the grid step)
        assert got[i] >= best - max(a[i], b[i]) * grid[1] / 2 - 1e-12


@pytest.mark.parametrize("ratio", [1.0, 0.5, 0.2, 0.08])
def test_feet_near_the_boundary_match_the_derivative_free_search(
        ratio: float, rng: np.random.Generator) -> None:
    # points within a few px of the boundary (where the fits evaluate them), cold and warm
    a, b = 50.0, 50.0 * ratio
    t = rng.uniform(0.0, 0.5 * math.pi, 300)
    n = np.column_stack((b * np.cos(t), a * np.sin(t)))
    n /= np.linalg.norm(n, axis=1)[:, None]
    d0 = rng.normal(0.0, 1.0, 300)
    X = np.abs(a * np.cos(t) + d0 * n[:, 0])
    Y = np.abs(b * np.sin(t) + d0 * n[:, 1])
    phi, c, s = _feet1(X, Y, a, b)
    np.testing.assert_allclose(np.hypot(X - a * c, Y - b * s), _golden_distance(X, Y, a, b),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(c * c + s * s, 1.0, atol=1e-14)
    # warm-started from the feet of a nearby ellipse (as the refinement does)
    a2, b2 = a * 1.002, b * 0.998
    _, cw, sw = _feet1(X, Y, a2, b2, phi)
    np.testing.assert_allclose(np.hypot(X - a2 * cw, Y - b2 * sw),
                               _golden_distance(X, Y, a2, b2), rtol=0, atol=1e-9)


def test_hard_points_from_poor_starts() -> None:
    # inside the evolute near the cusp, Newton from a poor start leaves the bracket: the
    # bisection safeguard must still find the nearest point; also on the axes
    a, b = 50.0, 4.0
    X = np.array([a - b * b / a - 0.3, 20.0, 49.0, 0.0, 45.0, 60.0])
    Y = np.array([1e-3, 0.1, 0.01, 2.0, 0.0, 0.0])
    _, c, s = _feet1(X, Y, a, b, np.full(X.size, 1.5))
    np.testing.assert_allclose(np.hypot(X - a * c, Y - b * s), _golden_distance(X, Y, a, b),
                               rtol=0, atol=1e-9)


def test_kernel_step_matches_lapack(rng: np.random.Generator) -> None:
    # the refinement kernel's 5×5 Cholesky solve (written out inside the compiled loop)
    for _ in range(50):
        Q = rng.normal(size=(5, 8))
        H = Q @ Q.T
        g = rng.normal(size=5)
        G = np.zeros((6, 6))
        G[:5, :5], G[:5, 5] = H, g
        for lam in (0.0, 1e-3, 10.0):
            Hd = H + lam * np.diag(np.diag(H))
            got = np.empty(5)
            assert K._solve(G, lam, False, got, np.empty((5, 7)))
            np.testing.assert_allclose(got, -np.linalg.solve(Hd, g), rtol=1e-9, atol=1e-12)
        got = np.empty(5)                      # θ held: the 4×4 system, no θ step
        assert K._solve(G, 0.0, True, got, np.empty((5, 7)))
        np.testing.assert_allclose(got[:4], -np.linalg.solve(H[:4, :4], g[:4]), rtol=1e-9,
                                   atol=1e-12)
        assert got[4] == 0.0
    G = np.zeros((6, 6))
    G[:5, :5] = np.diag([1.0, 1.0, -1.0, 1.0, 1.0])      # indefinite: no step
    assert not K._solve(G, 0.0, False, np.empty(5), np.empty((5, 7)))


_SAME_SOURCE = """
import json, math, sys
import numpy as np
sys.path.insert(0, {root!r})
from coinvision.geometry.ellipse import Ellipse, fit_ellipse
from coinvision.geometry.ellipse_batch import refine_ellipses
rng = np.random.default_rng(5)
e = Ellipse(100.0, 80.0, 40.0, 12.0, 0.6)
p = e.points(t=rng.uniform(0, 2 * math.pi, 80)) + rng.normal(0, 0.3, (80, 2))
f = fit_ellipse(p)
(g,) = refine_ellipses([p], [Ellipse(100.5, 80.2, 40.3, 12.2, 0.62)])
print(json.dumps([list(f.ellipse.params), f.rms, list(g.ellipse.params), g.rms]))
"""


def test_kernels_run_as_plain_python() -> None:
    # NUMBA_DISABLE_JIT=1 runs the same source as Python: the same fits
    root = str(Path(__file__).resolve().parents[1])
    runs = []
    for flag in ("1", "0"):
        env = {**os.environ, "NUMBA_DISABLE_JIT": flag}
        out = subprocess.run([sys.executable, "-c", _SAME_SOURCE.format(root=root)], env=env,
                             capture_output=True, text=True, check=True, timeout=300)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    py, jit = runs
    # the same operations in the same order; libm and LLVM may round differently (~1e-16
    # relative), which the stop leaves at that size: 1e-9 px is far above it
    np.testing.assert_allclose(py[0], jit[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(py[2], jit[2], rtol=0, atol=1e-9)
    assert py[1] == pytest.approx(jit[1], rel=1e-9)
    assert py[3] == pytest.approx(jit[3], rel=1e-9)


@pytest.mark.parametrize("ratio", [0.7, 0.08])
def test_refinement_gram_matches_finite_differences(ratio: float,
                                                   rng: np.random.Generator) -> None:
    e = Ellipse(0.3, -0.2, 1.4, 1.4 * ratio, 0.9)
    pts = e.points(t=rng.uniform(0, 2 * math.pi, 80)) + rng.normal(0, 0.02, (80, 2))
    xy = np.ascontiguousarray(pts.T)
    p = e.params
    G = E._evaluate(xy, p)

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
    ex = E._evaluate(xy, e.params)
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
