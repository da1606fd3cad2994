"""Tests of the batched fast paths of the camera decision against their one-at-a-time or
brute-force references (coinvision.camera, coinvision.normals.perspective).

References: scipy's bounded scalar minimiser and a dense grid for the Gauss–Newton fit of
1/f; the one-frame constructions (circle_poses, pencil_of_pair, pair_tilt, midplane_inner)
for the vectorised ones that are not themselves the one-frame code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from coinvision.camera.batched import _batch_pencil_ratio
from coinvision.camera.bias import orthographic_bias_deg
from coinvision.camera.conics import conic_matrix
from coinvision.camera.focal import _gauss_newton_1d
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses, pencil_of_pair
from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse
from tests.test_perspective import RADIUS, RATIO, H, W, angle, random_pose, toss_pairs


# ------------------------------------------------------------------ Gauss–Newton in 1/f
def _quadratic_ish(rng: np.random.Generator, m: int):
    """Residuals r_k(g) = a_k − b_k·g − c_k·g² (m, 2): nonlinear, one minimum near g*; and
    the coefficients, for the exact minimiser."""
    g_star = 1e-3
    b = rng.normal(size=(m, 2)) * 100.0
    c = rng.normal(size=(m, 2)) * 1e4
    a = b * g_star + c * g_star ** 2 + rng.normal(size=(m, 2)) * 0.05

    def residuals(gs):
        gs = np.asarray(gs, float)[:, None, None]
        return a[None] - b[None] * gs - c[None] * gs ** 2, np.ones((len(gs), m), bool)

    return residuals, (a, b, c)


def _exact_minimiser(coef, whiten, sel, lo, hi):
    """The cost Σ‖W(a − b·g − c·g²)‖² is a quartic in g: its minimum over [lo, hi] from the
    real roots of its derivative (numpy.roots) and the ends."""
    a, b, c = (np.einsum("mij,mj->mi", whiten[sel], x[sel]).ravel() for x in coef)
    # cost(g) = Σ (a − b g − c g²)²
    poly = np.polynomial.Polynomial
    cost = sum(poly([ai, -bi, -ci]) ** 2 for ai, bi, ci in zip(a, b, c))
    roots = cost.deriv().roots()
    cands = [lo, hi] + [r.real for r in roots if abs(r.imag) < 1e-12 and lo <= r.real <= hi]
    return min(cands, key=cost)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gauss_newton_finds_the_bounded_minimiser(seed):
    rng = np.random.default_rng(seed)
    m = 30
    residuals, coef = _quadratic_ish(rng, m)
    whiten = np.tile(np.eye(2) / 0.05, (m, 1, 1)) * rng.uniform(0.5, 2.0, (m, 1, 1))
    ok = np.ones(m, bool)
    sel = rng.random(m) < 0.8

    def cost(g):
        r = residuals([g])[0][0][sel]
        wr = np.einsum("mij,mj->mi", whiten[sel], r)
        return float(np.sum(wr * wr))

    lo, hi = 2e-4, 5e-3
    g = _gauss_newton_1d(residuals, whiten, ok, sel, 3e-3, lo, hi, xtol=1e-9 * hi)
    exact = _exact_minimiser(coef, whiten, sel, lo, hi)
    ref = minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-12}).x
    assert g is not None
    # stopped where the predicted decrease is at rounding level: well inside √ε relative,
    # where scipy's bounded minimiser (the former method) stops
    assert abs(g - exact) < 1e-8 * exact
    assert cost(g) - cost(exact) <= 1e-11 * cost(exact)
    assert abs(ref - exact) < 3e-8 * exact


def test_gauss_newton_clips_to_the_bracket_and_refuses_invalid(rng):
    m = 10
    residuals, _ = _quadratic_ish(rng, m)
    whiten = np.tile(np.eye(2), (m, 1, 1))
    ok, sel = np.ones(m, bool), np.ones(m, bool)
    # the minimum (near 1e-3) lies below the bracket: the lower end is the bounded minimiser
    g = _gauss_newton_1d(residuals, whiten, ok, sel, 4e-3, 3e-3, 5e-3, xtol=1e-15)
    assert g == 3e-3

    def invalid(gs):
        r, v = residuals(gs)
        v[:, 4] = False
        return r, v

    assert _gauss_newton_1d(invalid, whiten, ok, sel, 3e-3, 2e-4, 5e-3, xtol=1e-12) is None
    sel[4] = False                      # an invalid frame that is not selected does not matter
    assert _gauss_newton_1d(invalid, whiten, ok, sel, 3e-3, 2e-4, 5e-3, xtol=1e-12) is not None


# ----------------------------------------------------------------- batched pencil ratio
def test_batched_pencil_ratio_equals_pencil_of_pair(rng):
    _, pairs = toss_pairs(rng, 1300.0, 40, noise=True)
    pairs.append((pairs[0][0], Ellipse(pairs[0][1].cx, pairs[0][1].cy, 0.7 * pairs[0][0].a,
                                       0.7 * pairs[0][0].b, pairs[0][1].theta)))
    p = np.array([np.concatenate((o.params, i.params)) for o, i in pairs])
    measured, valid = _batch_pencil_ratio(p, RATIO)
    ref = [pencil_of_pair(o, i, ratio=RATIO).measured_ratio for o, i in pairs]
    assert np.all(valid)
    np.testing.assert_allclose(measured, ref, rtol=0, atol=1e-10)
    assert abs(measured[-1] - RATIO) > 0.05   # the wrong disk is seen as a wrong ratio


# --------------------------------------------------------------- vectorised orthographic bias
@pytest.mark.parametrize("f", [300.0, 1200.0, 3.0e4])
def test_rim_bias_equals_the_one_frame_construction(rng, f):
    cam = PinholeCamera.centred(f, W, H)
    outers = []
    for _ in range(25):
        c, n = random_pose(rng, cam, dist=(0.2 * f, 0.5 * f))
        outers.append(cam.ellipse_of_circle(c, n, RADIUS))
    for theta in np.radians([0.0, 45.0, 90.0, 135.0, 179.9]):   # the θ sweep, near face-on
        outers.append(Ellipse(400.0, 100.0, 40.0, 39.99, float(theta)))
    bias = orthographic_bias_deg(cam, outers)

    def one(ell):
        cands = normal_candidates_array(ell.b / ell.a, ell.theta)[0]
        return max(math.degrees(min(angle(x, p.normal) for x in cands))
                   for p in circle_poses(ell, cam, 1.0))

    np.testing.assert_allclose(bias, [one(e) for e in outers], rtol=0, atol=1e-9)
    # conic matrices take the one-conic-at-a-time path: same numbers
    as_conics = orthographic_bias_deg(cam, [conic_matrix(e) for e in outers])
    np.testing.assert_allclose(as_conics, bias, rtol=0, atol=1e-7)


def test_rim_bias_names_a_bad_frame_among_good_ones(rng):
    cam = PinholeCamera.centred(1200.0, W, H)
    c, n = random_pose(rng, cam)
    good = cam.ellipse_of_circle(c, n, RADIUS)
    with pytest.raises(ValueError, match="frame 1"):
        orthographic_bias_deg(cam, [conic_matrix(good), np.diag([1.0, -1.0, 1.0])])


# ------------------------------------------------------------- batched poses and pairs
# (the batched poses themselves: tests/test_camera_kernels.py, against the true circles)


@pytest.mark.parametrize("f", [None, 900.0, 1300.0, 3.0e4])
def test_concentric_pairs_batched_equals_one_frame(f):
    from coinvision.camera.pairs import _pick_one, concentric_pairs
    from coinvision.camera.pairs import rim_fit as _rim_fit
    from coinvision.ingest.metadata import TossMeta
    from tests.test_perspective_pipeline import CAM, _toss

    ms = _toss(CAM, n_frames=30, seed=3)
    meta = TossMeta()
    cam = None if f is None else PinholeCamera(f, CAM.u0, CAM.v0)
    radius = 0.5 * meta.coin_diameter_mm
    frames, pairs = concentric_pairs(ms, meta, cam, min_separation_px=0.3)
    ref_frames, ref = [], []
    for m in ms:
        ell, sep = _pick_one(_rim_fit(m), m.inner, cam, meta, radius, meta.coin_thickness_mm)
        if sep >= 0.3:
            ref_frames.append(m.frame)
            ref.append(ell)
    assert frames == ref_frames and len(frames) >= 10
    for (rim, carried), e in zip(pairs, ref):
        np.testing.assert_allclose(carried.ellipse.params[:4], e.params[:4], rtol=0, atol=1e-8)
        dth = abs(carried.ellipse.theta - e.theta)
        assert min(dth, math.pi - dth) < 1e-8
        assert carried.cov is not None and rim.ellipse.a > 0
