"""Lemma 1 corrected (docs/conventions.md §2): four candidate normals from one ellipse."""

from __future__ import annotations

import numpy as np
import pytest

from coinvision.geometry.disk_normals import (
    EDGE_ON_RATIO,
    FACE_ON_RATIO,
    SIGN_PATTERNS,
    candidates_from_ellipse,
    normal_candidates,
    normal_candidates_array,
    normal_se,
    project_disk,
)
from coinvision.geometry.ellipse import Ellipse


def _rotation_z_to(n: np.ndarray) -> np.ndarray:
    """Rodrigues rotation taking e_z to unit n (an independent construction of the disk)."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, n)
    c = float(z @ n)
    if np.linalg.norm(v) < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _image_points(n: np.ndarray, radius: float, centre=(0.0, 0.0), k: int = 721) -> np.ndarray:
    """Orthographic image (u, v) of a disk's rim: u = u0 + X, v = v0 − Y (docs/conventions.md
    §1)."""
    t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    circle = radius * np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    pts = circle @ _rotation_z_to(n / np.linalg.norm(n)).T
    return np.stack([centre[0] + pts[:, 0], centre[1] - pts[:, 1]], axis=1)


def _moments_ellipse(uv: np.ndarray) -> tuple[float, float, float]:
    """(a, b, θ) from the second moments of evenly spaced rim points: cov = M Mᵀ / 2."""
    d = uv - uv.mean(axis=0)
    cov = d.T @ d / len(d)
    evals, evecs = np.linalg.eigh(cov)
    a, b = np.sqrt(2 * max(evals[1], 0.0)), np.sqrt(2 * max(evals[0], 0.0))
    theta = np.arctan2(evecs[1, 1], evecs[0, 1]) % np.pi
    return float(a), float(b), float(theta)


def _assert_image_matches(n: np.ndarray, ell: Ellipse, tol: float = 1e-9) -> None:
    """The rim of a disk with normal n, radius a, projects onto ``ell`` (axes and angle)."""
    uv = _image_points(n, ell.a, (ell.cx, ell.cy))
    np.testing.assert_allclose(uv.mean(axis=0), (ell.cx, ell.cy), rtol=0, atol=1e-9)
    a, b, theta = _moments_ellipse(uv)
    assert a == pytest.approx(ell.a, rel=tol)
    assert b == pytest.approx(ell.b, rel=1e-6, abs=1e-6 * ell.a)  # sqrt of a small eigenvalue
    if ell.a - ell.b > 1e-6 * ell.a:
        dtheta = (theta - ell.theta + np.pi / 2) % np.pi - np.pi / 2
        assert abs(dtheta) < 1e-7
    du, dv = uv[:, 0] - ell.cx, uv[:, 1] - ell.cy
    x = du * np.cos(ell.theta) + dv * np.sin(ell.theta)      # along the major axis
    y = -du * np.sin(ell.theta) + dv * np.cos(ell.theta)     # along the minor axis
    if ell.b > 1e-6 * ell.a:
        np.testing.assert_allclose((x / ell.a) ** 2 + (y / ell.b) ** 2, 1.0, atol=1e-8)
    else:
        assert np.max(np.abs(y)) < 1e-6 * ell.a
        assert np.max(np.abs(x)) <= ell.a * (1 + 1e-12)


RATIOS = [0.0, 0.01, EDGE_ON_RATIO, 0.3, 0.5, 0.8, FACE_ON_RATIO, 0.999, 1.0]
THETAS = np.deg2rad([0.0, 1e-6, 15, 45, 89.999, 90, 90.001, 135, 179, 179.999999])


@pytest.mark.parametrize("c", RATIOS)
@pytest.mark.parametrize("theta", THETAS)
def test_candidates_unit_perpendicular_and_reproduce_the_ellipse(c, theta):
    ell = Ellipse(cx=812.5, cy=-40.25, a=57.0, b=57.0 * c, theta=float(theta))
    cand = candidates_from_ellipse(ell)
    assert cand.normals.shape == (4, 3)
    np.testing.assert_allclose(np.linalg.norm(cand.normals, axis=1), 1.0, atol=1e-12)
    major = np.array([np.cos(theta), -np.sin(theta), 0.0])
    np.testing.assert_allclose(cand.normals @ major, 0.0, atol=1e-12)
    assert cand.tilt == pytest.approx(np.arccos(c), abs=1e-12)
    for n in cand.normals:
        _assert_image_matches(n, ell)


def test_sign_pattern_row_order():
    c, theta = 0.6, 0.3
    s = np.sqrt(1 - c * c)
    mhat = np.array([np.sin(theta), np.cos(theta)])
    got = normal_candidates(c, theta).normals
    for row, (s1, s2) in zip(got, SIGN_PATTERNS):
        np.testing.assert_allclose(row, [s1 * s * mhat[0], s1 * s * mhat[1], s2 * c])
    assert got[0, 2] > 0 and got[1, 2] > 0 and got[2, 2] < 0 and got[3, 2] < 0
    np.testing.assert_allclose(got[3], -got[0])
    np.testing.assert_allclose(got[2], -got[1])


def test_true_normal_always_among_the_four(rng):
    normals = rng.normal(size=(400, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for n in normals:
        a, b, theta = _moments_ellipse(_image_points(n, 40.0, (300.0, 200.0)))
        cand = normal_candidates(b / a, theta).normals
        err = np.min(np.linalg.norm(cand - n, axis=1))
        assert err < 1e-9, (n, err)
        # The row chosen has the true face sign (σ₂ = sign N_Z).
        best = int(np.argmin(np.linalg.norm(cand - n, axis=1)))
        assert SIGN_PATTERNS[best, 1] == np.sign(n[2])


def test_array_matches_scalar(rng):
    c = rng.uniform(0, 1, 50)
    th = rng.uniform(-4, 4, 50)
    arr = normal_candidates_array(c, th)
    assert arr.shape == (50, 4, 3)
    for i in range(50):
        np.testing.assert_array_equal(arr[i], normal_candidates(c[i], th[i]).normals)


@pytest.mark.parametrize("bad", [(-0.1, 0.0), (1.1, 0.0), (np.nan, 0.0), (0.5, np.inf)])
def test_bad_input_raises(bad):
    with pytest.raises(ValueError):
        normal_candidates(*bad)


def test_flags_at_thresholds():
    assert normal_candidates(1.0, 0).face_on and not normal_candidates(1.0, 0).edge_on
    assert not normal_candidates(FACE_ON_RATIO, 0).face_on
    assert normal_candidates(FACE_ON_RATIO + 1e-6, 0).face_on
    assert normal_candidates(0.0, 0).edge_on
    assert not normal_candidates(EDGE_ON_RATIO, 0).edge_on
    assert normal_candidates(EDGE_ON_RATIO - 1e-6, 0).edge_on
    mid = normal_candidates(0.5, 0)
    assert not mid.face_on and not mid.edge_on
    custom = normal_candidates(0.9, 0, face_on_ratio=0.85, edge_on_ratio=0.95)
    assert custom.face_on and custom.edge_on


def test_project_disk_matches_independent_rim(rng):
    for _ in range(200):
        n = rng.normal(size=3)
        centre = tuple(rng.uniform(-1000, 1000, 2))
        ell = project_disk(n, 25.0, centre)
        assert 0 <= ell.theta < np.pi and ell.a >= ell.b >= 0
        assert (ell.cx, ell.cy) == centre
        assert ell.b == pytest.approx(25.0 * abs(n[2]) / np.linalg.norm(n), rel=1e-9)
        _assert_image_matches(n, ell)
        # and one of the candidates of that image is ±n
        cand = candidates_from_ellipse(ell).normals
        nn = n / np.linalg.norm(n)
        assert np.min(np.linalg.norm(cand - nn, axis=1)) < 1e-9


@pytest.mark.parametrize("n, theta", [((0, 0, 1), 0.0), ((0, 0, -3), 0.0),
                                      ((0, 1, 0), 0.0), ((1, 0, 0), np.pi / 2),
                                      ((1, -1, 0), 3 * np.pi / 4), ((1, 1, 1e-3), np.pi / 4)])
def test_project_disk_special_poses(n, theta):
    ell = project_disk(np.array(n, float), 10.0)
    assert ell.theta == pytest.approx(theta, abs=1e-9)
    _assert_image_matches(np.array(n, float), ell)


def test_project_disk_bad_input():
    with pytest.raises(ValueError):
        project_disk(np.zeros(3), 1.0)
    with pytest.raises(ValueError):
        project_disk(np.array([0, 0, 1.0]), 0.0)


@pytest.mark.parametrize("c", [0.05, 0.3, 0.7, 0.95])
def test_normal_se_matches_numerical_jacobian(c):
    theta, se_c, se_t = 0.7, 2e-3, 3e-3
    h = 1e-7

    def cand(cc, tt):
        return normal_candidates(cc, tt).normals[0]

    jc = (cand(c + h, theta) - cand(c - h, theta)) / (2 * h)
    jt = (cand(c, theta + h) - cand(c, theta - h)) / (2 * h)
    expected = np.sqrt(np.sum((jc * se_c) ** 2) + np.sum((jt * se_t) ** 2))
    assert normal_se(c, theta, se_c, se_t) == pytest.approx(expected, rel=1e-5)


def test_normal_se_face_on_and_validation():
    assert normal_se(1.0, 0.0, 1e-3, 1e-3) == np.inf
    assert normal_se(1.0, 0.0, 0.0, 1e-3) == 0.0
    assert normal_se(0.0, 0.0, 0.0, 1e-3) == pytest.approx(1e-3)
    with pytest.raises(ValueError):
        normal_se(0.5, 0.0, -1.0, 0.0)
