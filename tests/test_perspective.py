"""Tests of coinvision.camera against independent constructions.

Independent constructions used: 3-D circle points projected through the pinhole by hand and
fitted by an SVD conic fit; the orthographic projection of docs/conventions.md §1 (project_disk) and
Lemma 1 (normal_candidates) in the limit D → ∞; the true normals of the simulated circles.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.camera.bias import orthographic_bias_deg
from coinvision.camera.conics import conic_matrix, ellipse_from_conic
from coinvision.camera.focal import estimate_focal_length
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses, concentric_pose, pencil_of_pair, resolve_tilt
from coinvision.camera.settings import FocalLengthConfig
from coinvision.geometry.disk_normals import normal_candidates_array, project_disk
from coinvision.geometry.ellipse import Ellipse

RADIUS = 15.3
RATIO = 0.5
W, H = 640, 480


# ------------------------------------------------------------------------------- helpers
def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_pose(rng: np.random.Generator, cam: PinholeCamera, *, min_cos: float = 0.15,
                dist: tuple[float, float] = (250.0, 600.0)) -> tuple[np.ndarray, np.ndarray]:
    """A centre on the ray of a random pixel of the 640×480 field, and a normal toward the
    camera that is at least acos(min_cos) away from edge-on."""
    depth = rng.uniform(*dist)
    uv = rng.uniform([40, 40], [W - 40, H - 40])
    c = np.array([(uv[0] - cam.u0) / cam.f_px, -(uv[1] - cam.v0) / cam.f_px, -1.0]) * depth
    while True:
        n = random_unit(rng)
        if n @ c > 0:
            n = -n
        if -n @ c / np.linalg.norm(c) >= min_cos:
            return c, n


def circle_points(c: np.ndarray, n: np.ndarray, r: float, k: int = 64) -> np.ndarray:
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return c + r * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))


def hand_projection(cam: PinholeCamera, x: np.ndarray) -> np.ndarray:
    """u = u0 + f·X/(−Z), v = v0 − f·Y/(−Z), written out (independent of PinholeCamera)."""
    return np.column_stack((cam.u0 + cam.f_px * x[:, 0] / -x[:, 2],
                            cam.v0 - cam.f_px * x[:, 1] / -x[:, 2]))


def svd_conic(uv: np.ndarray) -> np.ndarray:
    """Conic matrix through points, by SVD on normalised coordinates."""
    m, s = uv.mean(axis=0), uv.std()
    x, y = (uv[:, 0] - m[0]) / s, (uv[:, 1] - m[1]) / s
    d = np.column_stack((x * x, x * y, y * y, x, y, np.ones_like(x)))
    A, B, C, D, E, F = np.linalg.svd(d)[2][-1]
    cn = np.array([[A, B / 2, D / 2], [B / 2, C, E / 2], [D / 2, E / 2, F]])
    t = np.array([[1 / s, 0, -m[0] / s], [0, 1 / s, -m[1] / s], [0, 0, 1]])
    return conic_matrix(t.T @ cn @ t)


def angle(u: np.ndarray, v: np.ndarray) -> float:
    return 2.0 * math.atan2(np.linalg.norm(u - v), np.linalg.norm(u + v))


def perturb(e: Ellipse, rng: np.random.Generator) -> Ellipse:
    """Fitted-ellipse noise: centre and a by 0.05 px, b/a by 0.001, θ by 0.05/a rad."""
    r = e.b / e.a + rng.normal(0, 0.001)
    a = e.a + rng.normal(0, 0.05)
    return Ellipse(e.cx + rng.normal(0, 0.05), e.cy + rng.normal(0, 0.05), a, r * a,
                   e.theta + rng.normal(0, 0.05 / e.a))


def toss_pairs(rng: np.random.Generator, f: float, n_frames: int, *, noise: bool,
               orthographic: bool = False) -> tuple[PinholeCamera, list]:
    """A coin crossing the field at one distance (coin 60–120 px across, 250–600 mm)."""
    cam = PinholeCamera.centred(f, W, H)
    dist = float(np.clip(f * 2 * RADIUS / rng.uniform(60, 120), 250, 600))
    pairs = []
    for k in range(n_frames):
        s = k / (n_frames - 1)
        uv = np.array([60 + 520 * s, 420 - 1440 * s * (1 - s)])
        c = np.array([(uv[0] - cam.u0) / f, -(uv[1] - cam.v0) / f, -1.0]) * dist
        n = random_unit(rng)
        if n @ c > 0:
            n = -n
        if -n @ c / np.linalg.norm(c) < 0.15:
            continue
        if orthographic:
            eo = project_disk(n, RADIUS * f / dist, tuple(uv))
            ei = project_disk(n, RATIO * RADIUS * f / dist, tuple(uv))
        else:
            eo = cam.ellipse_of_circle(c, n, RADIUS)
            ei = cam.ellipse_of_circle(c, n, RATIO * RADIUS)
        if noise:
            eo, ei = perturb(eo, rng), perturb(ei, rng)
        pairs.append((eo, ei))
    return cam, pairs


# ------------------------------------------------------------------------------- camera
def test_pinhole_is_orthographic_at_its_depth_and_tends_to_it(rng):
    s, u0, v0 = 2.6, 319.5, 239.5
    x = rng.uniform(-20, 20, size=(50, 3))
    for depth in (300.0, 3e4, 3e6):
        cam = PinholeCamera(s * depth, u0, v0)
        pts = x + np.array([0, 0, -depth])
        uv = cam.project(pts)
        ortho = np.column_stack((u0 + s * x[:, 0], v0 - s * x[:, 1]))
        # exact at Z = −D, off by s·X·z/D for points at depth D − z
        assert np.max(np.abs(uv - ortho)) <= 1.01 * s * 20 * 20 / (depth - 20)
    cam = PinholeCamera(1000.0, u0, v0)
    pts = np.array([[3.0, 4.0, -500.0]])
    np.testing.assert_allclose(cam.project(pts), [[u0 + 6.0, v0 - 8.0]], rtol=0, atol=1e-12)


def test_K_P_and_rays_agree_with_projection(rng):
    cam = PinholeCamera(1234.0, 300.0, 250.0)
    np.testing.assert_array_equal(cam.P, cam.K @ np.diag([1.0, -1.0, -1.0]))
    pts = rng.uniform([-50, -50, -600], [50, 50, -250], size=(20, 3))
    h = (cam.P @ pts.T).T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], hand_projection(cam, pts), atol=1e-9)
    np.testing.assert_allclose(cam.project(pts), hand_projection(cam, pts), atol=1e-9)
    rays = cam.rays(cam.project(pts))
    np.testing.assert_allclose(rays, pts / np.linalg.norm(pts, axis=1, keepdims=True),
                               atol=1e-12)
    with pytest.raises(ValueError, match="in front"):
        cam.project(np.array([[0.0, 0.0, 1.0]]))
    with pytest.raises(ValueError):
        PinholeCamera(0.0, 1.0, 1.0)


def test_image_of_circle_matches_projected_points(rng):
    for _ in range(25):
        cam = PinholeCamera.centred(rng.uniform(900, 1800), W, H)
        c, n = random_pose(rng, cam)
        conic = cam.image_of_circle(c, n, RADIUS)
        uv = hand_projection(cam, circle_points(c, n, RADIUS))
        fitted = svd_conic(uv)
        assert np.allclose(conic, fitted, atol=1e-9) or np.allclose(conic, -fitted, atol=1e-9)
        ell = cam.ellipse_of_circle(c, n, RADIUS)
        assert 0 < ell.b <= ell.a and 0 <= ell.theta < math.pi
        assert np.max(ell.distance(uv)) < 1e-8


def test_image_of_circle_orthographic_limit():
    s = 2.6
    n = np.array([0.3, -0.5, 0.81])
    n /= np.linalg.norm(n)
    for depth in (1e4, 1e6):
        cam = PinholeCamera(s * depth, 319.5, 239.5)
        ell = cam.ellipse_of_circle(np.array([10.0, 5.0, -depth]), n, RADIUS)
        ref = project_disk(n, RADIUS * s, (319.5 + s * 10, 239.5 - s * 5))
        tol = 50.0 * RADIUS / depth * RADIUS * s
        np.testing.assert_allclose(ell.params[:4], ref.params[:4], atol=tol)
        assert abs(ell.theta - ref.theta) < 50 * RADIUS / depth


def test_image_of_circle_rejects_behind_and_edge_on():
    cam = PinholeCamera(1000.0, 320.0, 240.0)
    with pytest.raises(ValueError, match="in front"):
        cam.image_of_circle(np.array([0.0, 0.0, -10.0]), np.array([1.0, 0.0, 0.0]), RADIUS)
    c = np.array([20.0, 0.0, -400.0])
    n_edge = np.cross(c, [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="edge-on"):
        cam.image_of_circle(c, n_edge, RADIUS)


def test_conic_matrix_inputs_and_errors():
    ell = Ellipse(300.0, 200.0, 40.0, 20.0, 0.4)
    m = conic_matrix(ell)
    assert np.isclose(np.linalg.norm(m), 1.0) and m[0, 0] + m[1, 1] > 0
    np.testing.assert_allclose(conic_matrix(-7 * m), m)
    coeffs = np.array([m[0, 0], 2 * m[0, 1], m[1, 1], 2 * m[0, 2], 2 * m[1, 2], m[2, 2]])
    np.testing.assert_allclose(conic_matrix(coeffs), m)

    class FitLike:
        ellipse = ell

    np.testing.assert_allclose(conic_matrix(FitLike()), m)
    back = ellipse_from_conic(m)
    np.testing.assert_allclose(back.params, ell.params, atol=1e-9)
    for bad in (np.zeros((3, 3)), np.full(6, np.nan), np.ones(4)):
        with pytest.raises(ValueError):
            conic_matrix(bad)
    with pytest.raises(ValueError):
        ellipse_from_conic(np.diag([1.0, -1.0, 1.0]))     # a hyperbola


# -------------------------------------------------------------------------- circle poses
def test_circle_poses_recover_truth_and_both_reproduce_the_conic(rng):
    for _ in range(40):
        cam = PinholeCamera.centred(rng.uniform(900, 1800), W, H)
        c, n = random_pose(rng, cam)
        conic = cam.image_of_circle(c, n, RADIUS)
        poses = circle_poses(conic, cam, RADIUS)
        assert len(poses) == 2
        err = [angle(p.normal, n) for p in poses]
        best = poses[int(np.argmin(err))]
        assert min(err) < 1e-8
        np.testing.assert_allclose(best.centre, c, atol=1e-6 * np.linalg.norm(c))
        for normal, centre in poses:          # the ambiguity is genuine
            assert np.isclose(np.linalg.norm(normal), 1.0)
            assert normal @ centre < 0 and centre[2] < 0
            again = cam.image_of_circle(centre, normal, RADIUS)
            np.testing.assert_allclose(again, conic, atol=1e-8)


@pytest.mark.parametrize("theta_deg", np.linspace(0.0, 180.0, 13))
def test_circle_poses_tend_to_lemma1_in_order(theta_deg):
    """D → ∞ with f/D fixed: the poses become Lemma 1's rows 0 and 1, in that order."""
    s, beta = 2.6, math.radians(50.0)
    th = math.radians(theta_deg)
    m_hat = np.array([math.sin(th), math.cos(th), 0.0])
    n = math.sin(beta) * m_hat + np.array([0, 0, math.cos(beta)])
    for depth, tol in ((1e4, 1e-2), (1e7, 1e-5)):
        cam = PinholeCamera(s * depth, 319.5, 239.5)
        conic = cam.image_of_circle(np.array([8.0, -6.0, -depth]), n, RADIUS)
        ell = ellipse_from_conic(conic)
        cands = normal_candidates_array(ell.b / ell.a, ell.theta)[0]
        poses = circle_poses(conic, cam, RADIUS)
        assert angle(poses[0].normal, cands[0]) < tol
        assert angle(poses[1].normal, cands[1]) < tol


def test_circle_poses_face_on_and_heads_flag():
    cam = PinholeCamera(1200.0, 319.5, 239.5)
    c = np.array([60.0, -40.0, -400.0])
    n = -c / np.linalg.norm(c)                     # squarely facing the camera, off-axis
    poses = circle_poses(cam.image_of_circle(c, n, RADIUS), cam, RADIUS)
    for p in poses:
        assert angle(p.normal, n) < 1e-7
        np.testing.assert_allclose(p.centre, c, atol=1e-6)
    flipped = circle_poses(cam.image_of_circle(c, n, RADIUS), cam, RADIUS,
                           heads_visible=False)
    assert angle(flipped[0].normal, -n) < 1e-7
    with pytest.raises(ValueError):
        circle_poses(np.diag([1.0, -1.0, 1.0]), cam, RADIUS)
    with pytest.raises(ValueError):
        circle_poses(cam.image_of_circle(c, n, RADIUS), cam, 0.0)


@pytest.mark.parametrize("cos_view", [0.02, 0.05])
def test_near_edge_on_is_finite_and_right(rng, cos_view):
    cam = PinholeCamera(1200.0, 319.5, 239.5)
    c = np.array([80.0, 50.0, -350.0])
    d = -c / np.linalg.norm(c)
    t = np.cross(d, random_unit(rng))
    t /= np.linalg.norm(t)
    n = cos_view * d + math.sqrt(1 - cos_view ** 2) * t
    outer = cam.image_of_circle(c, n, RADIUS)
    inner = cam.image_of_circle(c, n, RATIO * RADIUS)
    poses = circle_poses(outer, cam, RADIUS)
    assert all(np.all(np.isfinite(p.normal)) for p in poses)
    assert min(angle(p.normal, n) for p in poses) < 1e-6
    pose = concentric_pose(outer, inner, cam, radius_outer=RADIUS, ratio=RATIO)
    assert angle(pose.normal, n) < 1e-6


# ------------------------------------------------------------------------ concentric pair
def test_concentric_pose_unique_and_right(rng):
    for _ in range(40):
        cam = PinholeCamera.centred(rng.uniform(900, 1800), W, H)
        c, n = random_pose(rng, cam)
        outer = cam.image_of_circle(c, n, RADIUS)
        inner = cam.image_of_circle(c, n, RATIO * RADIUS)
        normal, centre, uv_c, line = concentric_pose(outer, inner, cam, radius_outer=RADIUS,
                                                     ratio=RATIO)
        assert angle(normal, n) < 1e-8
        np.testing.assert_allclose(centre, c, atol=1e-6 * np.linalg.norm(c))
        np.testing.assert_allclose(uv_c, hand_projection(cam, c[None])[0], atol=1e-7)
        # the vanishing line holds the images of the plane's points at infinity
        helper = random_unit(rng)
        for d in (np.cross(n, helper), np.cross(n, np.cross(n, helper))):
            vp = cam.P @ d
            assert abs(line @ vp) < 1e-9 * np.linalg.norm(vp)
        pose = concentric_pose(outer, inner, cam, radius_outer=RADIUS, ratio=RATIO)
        assert angle(pose.polar_normal, n) < 1e-7
        assert abs(pose.measured_ratio - RATIO) < 1e-9
        assert pose.centre_residual_px < 1e-7


@pytest.mark.parametrize("theta_deg", np.linspace(0.0, 180.0, 13))
@pytest.mark.parametrize("offaxis", [(0.0, 0.0), (250.0, -180.0)])
def test_concentric_theta_sweep(theta_deg, offaxis):
    cam = PinholeCamera(1100.0, 319.5, 239.5)
    uv = np.array([cam.u0 + offaxis[0], cam.v0 + offaxis[1]])
    c = np.array([(uv[0] - cam.u0) / cam.f_px, -(uv[1] - cam.v0) / cam.f_px, -1.0]) * 400.0
    th, beta = math.radians(theta_deg), math.radians(40.0)
    n = np.array([math.sin(beta) * math.sin(th), math.sin(beta) * math.cos(th),
                  math.cos(beta)])
    outer = cam.image_of_circle(c, n, RADIUS)
    inner = cam.image_of_circle(c, n, RATIO * RADIUS)
    pose = concentric_pose(outer, inner, cam, radius_outer=RADIUS, ratio=RATIO)
    assert angle(pose.normal, n) < 1e-8
    tilt = resolve_tilt(outer, inner, ratio=RATIO)
    ell = ellipse_from_conic(outer)
    cands = normal_candidates_array(ell.b / ell.a, ell.theta)[0]
    assert tilt.candidate_index == int(np.argmax(cands[:2] @ n))
    assert tilt.confident


def test_concentric_face_on_on_axis():
    cam = PinholeCamera(1100.0, 319.5, 239.5)
    c, n = np.array([0.0, 0.0, -400.0]), np.array([0.0, 0.0, 1.0])
    outer = cam.image_of_circle(c, n, RADIUS)
    inner = cam.image_of_circle(c, n, RATIO * RADIUS)
    pencil = pencil_of_pair(outer, inner, ratio=RATIO)
    assert abs(abs(pencil.vanishing_line[2]) - 1.0) < 1e-9      # the line at infinity
    pose = concentric_pose(outer, inner, cam, radius_outer=RADIUS, ratio=RATIO)
    assert angle(pose.normal, n) < 1e-8 and np.all(np.isfinite(pose.centre))
    tilt = resolve_tilt(outer, inner, ratio=RATIO)
    assert not tilt.confident and math.isfinite(tilt.z)


@pytest.mark.parametrize("ratio", [0.3, 0.5, 0.8])
def test_pencil_measures_the_ratio(rng, ratio):
    cam = PinholeCamera.centred(1300.0, W, H)
    c, n = random_pose(rng, cam)
    pencil = pencil_of_pair(cam.image_of_circle(c, n, RADIUS),
                            cam.image_of_circle(c, n, ratio * RADIUS), ratio=ratio)
    assert abs(pencil.measured_ratio - ratio) < 1e-9
    free = pencil_of_pair(cam.image_of_circle(c, n, RADIUS),
                          cam.image_of_circle(c, n, ratio * RADIUS))
    np.testing.assert_allclose(free.centre_uv, pencil.centre_uv, atol=1e-8)


def test_polar_normal_sensitivity_to_f(rng):
    """½·sin 2γ·δ: the documented error of the polar normal for a relative error δ in f."""
    cam = PinholeCamera.centred(1200.0, W, H)
    delta = 1e-4
    for _ in range(10):
        c, n = random_pose(rng, cam, min_cos=0.3)
        outer = cam.image_of_circle(c, n, RADIUS)
        inner = cam.image_of_circle(c, n, RATIO * RADIUS)
        wrong = PinholeCamera(cam.f_px * (1 + delta), cam.u0, cam.v0)
        p0 = concentric_pose(outer, inner, cam, radius_outer=RADIUS, ratio=RATIO)
        p1 = concentric_pose(outer, inner, wrong, radius_outer=RADIUS, ratio=RATIO)
        gamma = math.acos(abs(p0.polar_normal[2]))
        expected = 0.5 * math.sin(2 * gamma) * delta
        assert abs(angle(p0.polar_normal, p1.polar_normal) - expected) < 0.02 * expected + 1e-9


# -------------------------------------------------------------------------- focal length
@pytest.mark.parametrize("f", [900.0, 1300.0, 1800.0])
def test_focal_length_noiseless(rng, f):
    cam, pairs = toss_pairs(rng, f, 40, noise=False)
    est = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
    assert not est.orthographic
    assert abs(est.f_px - f) / f < 1e-6
    fhat, se, res = est
    assert fhat == est.f_px and se > 0 and res.shape == (len(pairs),)
    assert np.all(np.isfinite(est.frame_f_px[est.used]))
    assert est.n_used >= 10
    assert all(bool(r) != bool(u) for r, u in zip(est.reasons, est.used))


def test_focal_residuals_memo_is_bit_equal(rng):
    """The memoised residuals (per trial g) are the batched computation's, to the bit, in
    any order and grouping of the trial values; the estimate is that of a fresh fit."""
    from coinvision.camera.focal import _measure_pairs, _usable_pairs
    from coinvision.camera.settings import DEFAULT_FOCAL_CONFIG

    cam, pairs = toss_pairs(rng, 1300.0, 30, noise=True)
    p, cov, _, _ = _usable_pairs(pairs, RATIO, DEFAULT_FOCAL_CONFIG)
    pr = _measure_pairs(p, cov, cam.u0, cam.v0, RATIO, DEFAULT_FOCAL_CONFIG)
    gs = np.geomspace(1e-4, 2e-3, 9)
    want_r, want_v = pr.residuals(gs, pr.pole0, pr.ct0, pr.centre0, 1)   # not memoised
    pr.residuals0(gs[[4, 1]])                                           # fill part of it
    for sel in ([0, 1, 2], [8, 4, 4, 0], list(range(9))):
        r, v = pr.residuals0(gs[sel])
        assert r.tobytes() == want_r[sel].tobytes() and v.tobytes() == want_v[sel].tobytes()
    a = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
    b = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
    assert a.f_px == b.f_px and a.se_f_px == b.se_f_px


def test_focal_length_noisy_within_5_percent(rng):
    for f in (950.0, 1250.0, 1500.0, 1750.0):
        cam, pairs = toss_pairs(rng, f, 80, noise=True)
        est = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
        assert not est.orthographic
        assert abs(est.f_px - f) / f < 0.05
        assert abs(est.f_px - f) < 4 * est.se_f_px
        assert est.f_lower_bound_px < est.f_px


def test_focal_length_rejects_bad_frames(rng):
    cam, pairs = toss_pairs(rng, 1200.0, 60, noise=True)
    clean = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
    bad = [3, 17, 31]
    for k in bad:                       # the inner disk found 3 px off: inconsistent pairs
        eo, ei = pairs[k]
        pairs[k] = (eo, Ellipse(ei.cx + 3.0, ei.cy - 2.0, ei.a, ei.b, ei.theta))
    est = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
    assert not np.any(est.used[bad])
    assert all(est.reasons[k] for k in bad)
    # three frames fewer may move the estimate by about √(3/45) of its standard error
    assert abs(est.f_px - clean.f_px) < clean.se_f_px


@pytest.mark.parametrize("noise", [False, True])
def test_focal_length_orthographic_renders(rng, noise):
    cam, pairs = toss_pairs(rng, 1200.0, 50, noise=noise, orthographic=True)
    est = estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=RATIO)
    assert est.orthographic
    assert est.f_px == math.inf and est.se_f_px == math.inf
    assert 1200.0 < est.f_lower_bound_px < math.inf
    assert not np.any(np.isnan(est.residuals)) and not np.any(np.isnan(est.frame_f_px))


def test_focal_length_errors(rng):
    cam, pairs = toss_pairs(rng, 1200.0, 10, noise=False)
    with pytest.raises(ValueError, match="usable frames"):
        estimate_focal_length(pairs[:2], principal_point=(cam.u0, cam.v0), ratio=RATIO)
    with pytest.raises(ValueError, match="ratio"):
        estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=1.5)
    with pytest.raises(ValueError, match="usable frames"):   # every pair is inconsistent
        estimate_focal_length(pairs, principal_point=(cam.u0, cam.v0), ratio=0.3,
                              config=FocalLengthConfig(ratio_tolerance=0.05))


# --------------------------------------------------------------------------------- tilt
def test_tilt_noiseless_picks_the_nearest_candidate(rng):
    cam = PinholeCamera.centred(1200.0, W, H)
    checked = 0
    for _ in range(150):
        c, n = random_pose(rng, cam, min_cos=0.3)
        outer = cam.ellipse_of_circle(c, n, RADIUS)
        inner = cam.ellipse_of_circle(c, n, RATIO * RADIUS)
        cands = normal_candidates_array(outer.b / outer.a, outer.theta)[0]
        ang = [angle(cands[i], n) for i in range(2)]
        if abs(ang[0] - ang[1]) < math.radians(10):   # candidates not clearly distinct
            continue
        checked += 1
        heads = resolve_tilt(outer, inner, ratio=RATIO)
        assert heads.candidate_index == int(np.argmin(ang))
        assert heads.sigma1 == (1 if heads.candidate_index == 0 else -1)
        tails = resolve_tilt(outer, inner, ratio=RATIO, heads_visible=False)
        assert tails.candidate_index == 3 - heads.candidate_index
        # with the tails face seen, the heads normal −n is that row
        assert int(np.argmin([angle(cands[i], -n) for i in range(4)])) == tails.candidate_index
    assert checked > 80


def test_tilt_noisy_confident_frames_are_right(rng):
    cam = PinholeCamera.centred(1200.0, W, H)
    confident = wrong = 0
    trials = 150
    for _ in range(trials):
        c, n = random_pose(rng, cam)
        outer = cam.ellipse_of_circle(c, n, RADIUS)
        inner = cam.ellipse_of_circle(c, n, RATIO * RADIUS)
        cands = normal_candidates_array(outer.b / outer.a, outer.theta)[0]
        true_row = int(np.argmax(cands[:2] @ n))
        tilt = resolve_tilt(perturb(outer, rng), perturb(inner, rng), ratio=RATIO)
        assert math.isfinite(tilt.z) and tilt.se_offset_px > 0
        if tilt.confident:
            confident += 1
            wrong += int(tilt.candidate_index != true_row)
    assert wrong == 0
    assert confident > 0.5 * trials


def test_tilt_not_confident_under_orthographic_projection(rng):
    for _ in range(10):
        n = random_unit(rng)
        n[2] = abs(n[2]) + 0.2
        n /= np.linalg.norm(n)
        outer = project_disk(n, 40.0, (300.0, 200.0))
        inner = project_disk(n, 20.0, (300.0, 200.0))
        tilt = resolve_tilt(perturb(outer, rng), perturb(inner, rng), ratio=RATIO)
        assert abs(tilt.z) < 4.5
        exact = resolve_tilt(outer, inner, ratio=RATIO)
        assert abs(exact.offset_px) < 1e-8 and not exact.confident


# --------------------------------------------------------------------- orthographic bias
def test_orthographic_bias_against_truth_and_limit(rng):
    cam = PinholeCamera.centred(1200.0, W, H)
    outers, inners, expected = [], [], []
    for _ in range(20):
        c, n = random_pose(rng, cam)
        eo = cam.ellipse_of_circle(c, n, RADIUS)
        outers.append(eo)
        inners.append(cam.ellipse_of_circle(c, n, RATIO * RADIUS))
        cands = normal_candidates_array(eo.b / eo.a, eo.theta)[0]
        expected.append(math.degrees(min(angle(x, n) for x in cands)))
    bias = orthographic_bias_deg(cam, outers, inners, ratio=RATIO)
    np.testing.assert_allclose(bias, expected, atol=1e-6)
    rim_only = orthographic_bias_deg(cam, outers)
    assert np.all(rim_only >= bias - 1e-9)
    s, n = 2.6, np.array([0.4, 0.2, 0.89])
    n /= np.linalg.norm(n)
    far = []
    for depth in (1e3, 1e5):
        far_cam = PinholeCamera(s * depth, 319.5, 239.5)
        c = np.array([60.0, 40.0, -depth])          # a fixed lateral offset
        eo = far_cam.ellipse_of_circle(c, n, RADIUS)
        ei = far_cam.ellipse_of_circle(c, n, RATIO * RADIUS)
        far.append(orthographic_bias_deg(far_cam, [eo], [ei], ratio=RATIO)[0])
    assert far[1] < 0.02 * far[0] and far[0] > 0.5
    with pytest.raises(ValueError, match="frame 0"):
        orthographic_bias_deg(cam, [np.diag([1.0, -1.0, 1.0])])
