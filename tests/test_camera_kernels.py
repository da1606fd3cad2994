"""The batched conic and pose constructions of coinvision.camera.batched against independent
references: the circle itself: a random true pose, its image conic fitted exactly through
projected points of the circle (an SVD null vector; no code of coinvision.camera), and the
facts each construction must reproduce (the true normal is one of the two cone normals, the
true pose one of the two placed poses, the true centre's image one of the two poles).
"""

from __future__ import annotations

import numpy as np
import pytest

from coinvision.camera.batched import (
    _batch_centre_on,
    _batch_circle_image_centres,
    _batch_cone_normals,
    _batch_place,
    _batch_poles_and_normals,
)
from coinvision.camera.conics import _plane_basis
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import _cone_normals, _place, _predicted_poles
from tests.test_perspective import RADIUS, H, W, circle_points, random_pose


def _conic_through(uv: np.ndarray) -> np.ndarray:
    """The conic matrix (3, 3) through image points (k ≥ 5, 2): the null vector of the design
    matrix [u², uv, v², u, v, 1] (in coordinates scaled to ~1, for conditioning), unit norm,
    positive 2×2 trace."""
    s = 1.0 / np.max(np.abs(uv))
    u, v = uv[:, 0] * s, uv[:, 1] * s
    a = np.column_stack((u * u, u * v, v * v, u, v, np.ones_like(u)))
    c = np.linalg.svd(a)[2][-1]
    m = np.array([[c[0], c[1] / 2, c[3] / 2], [c[1] / 2, c[2], c[4] / 2],
                  [c[3] / 2, c[4] / 2, c[5]]])
    t = np.diag([s, s, 1.0])
    m = t @ m @ t                              # back to px
    m /= np.linalg.norm(m)
    return -m if m[0, 0] + m[1, 1] < 0 else m


def _true_circles(rng, cam, k):
    """k random true poses (centres, normals toward the camera) and their exact image conics."""
    cs, ns, conics = [], [], []
    for _ in range(k):
        c, n = random_pose(rng, cam, dist=(0.2 * cam.f_px, 0.5 * cam.f_px))
        cs.append(c)
        ns.append(n)
        conics.append(_conic_through(cam.project(circle_points(c, n, RADIUS, 12))))
    return np.array(cs), np.array(ns), np.array(conics)


def _cone(cam, conic):
    q = cam.P.T @ conic @ cam.P
    return q / np.linalg.norm(q)


# ------------------------------------------------------------------------- plane basis
def test_plane_basis_is_right_handed_orthonormal(rng):
    n = rng.normal(size=(50, 3))
    n = np.vstack((n, np.eye(3), -np.eye(3), [[0.9, 0.4359, 0.0]]))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e1, e2 = _plane_basis(n)
    for a, b in ((e1, e1), (e2, e2)):
        np.testing.assert_allclose(np.sum(a * b, axis=1), 1.0, rtol=0, atol=1e-15)
    for a, b in ((e1, e2), (e1, n), (e2, n)):
        np.testing.assert_allclose(np.sum(a * b, axis=1), 0.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.cross(e1, e2), n, rtol=0, atol=1e-15)


# ----------------------------------------------------------------- poses from one conic
@pytest.mark.parametrize("f", [400.0, 1300.0, 2.0e4])
def test_cone_normals_and_placed_poses_contain_the_truth(rng, f):
    """The true normal is ∥ one of the two cone normals, and placing the circle on that plane
    gives the true centre; the other pose images onto the same conic (the two-fold
    ambiguity). Tolerances: the conic is fitted through 12 exact points in double precision
    (relative error ~1e-13, amplified by the cone's conditioning at long range, f = 2e4)."""
    cam = PinholeCamera.centred(f, W, H)
    cs, ns, conics = _true_circles(rng, cam, 15)
    q = np.array([_cone(cam, c) for c in conics])
    normals, valid = _batch_cone_normals(q)
    assert np.all(valid)
    units = normals / np.linalg.norm(normals, axis=2, keepdims=True)
    err = np.min(1.0 - np.abs(np.einsum("mki,mi->mk", units, ns)), axis=1)
    assert np.all(err < 1e-9)
    placed_n, placed_c, ok = _batch_place(q, normals, RADIUS)
    assert np.all(ok)
    for j in range(len(cs)):
        d = [np.linalg.norm(placed_n[j, a] - ns[j])
             + np.linalg.norm(placed_c[j, a] - cs[j]) / np.linalg.norm(cs[j]) for a in (0, 1)]
        a = int(np.argmin(d))
        assert d[a] < 1e-6
        other = cam.project(circle_points(placed_c[j, 1 - a], placed_n[j, 1 - a], RADIUS, 12))
        h = np.column_stack((other, np.ones(len(other))))
        resid = np.einsum("ki,ij,kj->k", h, conics[j], h) / np.einsum("ki,ki->k", h, h)
        assert np.max(np.abs(resid)) < 1e-9
        # the one-frame functions are the batch of one
        n1 = _cone_normals(q[j])
        assert min(1 - abs(n1[0] @ ns[j]), 1 - abs(n1[1] @ ns[j])) < 1e-9
        pose = _place(q[j], ns[j], RADIUS, True)
        np.testing.assert_allclose(pose.centre, cs[j], rtol=1e-6)
        np.testing.assert_allclose(_place(q[j], ns[j], RADIUS, False).normal, -pose.normal)


def test_degenerate_cones_are_flagged_and_the_one_frame_call_raises():
    q = np.array([np.diag([1.0, 1.0, 1.0]), np.diag([1.0, -1.0, 0.0]),
                  np.diag([1.0, 2.0, -3.0])])
    _, valid = _batch_cone_normals(q)
    assert valid.tolist() == [False, False, True]
    with pytest.raises(ValueError, match="degenerate"):
        _cone_normals(q[0])
    with pytest.raises(ValueError, match="does not cut the cone"):   # a plane along a ruling
        _place(np.diag([1.0, 1.0, -1.0]), np.array([1.0, 0.0, 1.0]), RADIUS, True)


@pytest.mark.parametrize("f", [400.0, 1300.0, 2.0e4])
def test_predicted_poles_contain_the_true_centres_image(rng, f):
    """For the true f, one of the two predicted centre images is the projection of the true
    centre (1e-6 px: the conic's fit error, amplified at long range) and one of the two
    normals the true one."""
    cam = PinholeCamera.centred(f, W, H)
    cs, ns, conics = _true_circles(rng, cam, 15)
    poles, valid, normals = _batch_poles_and_normals(
        _batch_centre_on(conics, cam.u0, cam.v0), 1.0 / f, cam.u0, cam.v0)
    assert np.all(valid)
    true_uv = cam.project(cs)
    d = np.min(np.linalg.norm(poles - true_uv[:, None, :], axis=2), axis=1)
    assert np.all(d < 1e-6)
    units = normals / np.linalg.norm(normals, axis=2, keepdims=True)
    assert np.all(np.min(1 - np.abs(np.einsum("mki,mi->mk", units, ns)), axis=1) < 1e-9)
    # one g per conic, and the one-frame call: the same numbers
    per, _, _ = _batch_poles_and_normals(_batch_centre_on(conics, cam.u0, cam.v0),
                                         np.full(len(cs), 1.0 / f), cam.u0, cam.v0)
    assert np.array_equal(per, poles)
    one, _ = _predicted_poles(conics[0], 1.0 / f, cam.u0, cam.v0)
    assert np.min(np.linalg.norm(one - true_uv[0], axis=1)) < 1e-6


def test_circle_image_centres_are_the_fitted_conics_centres(rng):
    cam = PinholeCamera.centred(900.0, W, H)
    cs, ns, conics = _true_circles(rng, cam, 15)
    uv, ok = _batch_circle_image_centres(cam, cs, ns, RADIUS)
    assert np.all(ok)
    ref = np.array([-np.linalg.solve(c[:2, :2], c[:2, 2]) for c in conics])
    np.testing.assert_allclose(uv, ref, rtol=0, atol=1e-7)
    # a circle behind the camera is flagged
    _, ok = _batch_circle_image_centres(cam, np.array([[0.0, 0.0, 50.0]]),
                                        np.array([[0.0, 0.0, 1.0]]), RADIUS)
    assert not ok[0]
