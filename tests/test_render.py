"""The renderer against its own truth, and its options (docs/conventions.md §1 conventions)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse
from coinvision.physics.coin import US_HALF_DOLLAR, Coin
from coinvision.synth.camera import CameraParams, _circle_conic, _conic_to_ellipse
from coinvision.synth.render import (
    RenderParams,
    camera_motion,
    frames_in_view,
    leaving_toss,
    make_background,
    pose_truth,
    render_pose,
    render_toss,
)
from coinvision.synth.simulate import TossParams, rotation_matrix

FLAT = Coin(15.3, 0.0, 11.34)
BG = 200.0
BLACK = 30.0
WHITE = 235.0
THETAS = np.radians(np.arange(0, 181, 15))
BETAS = [0.0, 0.5, 1.0, math.acos(0.2)]  # face-on … b/a = 0.2


def moments_ellipse(w: np.ndarray) -> tuple[float, float, float, float, float]:
    """Ellipse (cx, cy, a, b, θ) from the grey-level moments of a filled-ellipse weight image.

    For a uniformly filled ellipse the covariance is diag(a²/4, b²/4) in its axes; the pixel
    grid adds 1/12 px² to each variance (Sheppard's correction, removed here).
    """
    h, wd = w.shape
    vv, uu = np.mgrid[0:h, 0:wd].astype(float)
    m0 = w.sum()
    cu, cv = (w * uu).sum() / m0, (w * vv).sum() / m0
    cov = np.array([[(w * (uu - cu) ** 2).sum(), (w * (uu - cu) * (vv - cv)).sum()],
                    [(w * (uu - cu) * (vv - cv)).sum(), (w * (vv - cv) ** 2).sum()]]) / m0
    cov -= np.eye(2) / 12.0
    ev, vec = np.linalg.eigh(cov)
    theta = math.atan2(vec[1, 1], vec[0, 1]) % math.pi
    return cu, cv, 2 * math.sqrt(ev[1]), 2 * math.sqrt(max(ev[0], 0.0)), theta


def pose_for(theta: float, beta: float, view: np.ndarray | None = None) -> np.ndarray:
    """Body rotation whose heads normal is tilted by β from the line of sight, major axis at
    image angle θ (exactly so for an orthographic camera)."""
    major = np.array([math.cos(theta), -math.sin(theta), 0.0])
    minor = np.array([math.sin(theta), math.cos(theta), 0.0])
    n = math.sin(beta) * minor + math.cos(beta) * np.array([0.0, 0.0, 1.0])
    g = np.column_stack([major, np.cross(n, major), n])
    if view is not None:  # turn the +Z line of sight onto ``view``
        z = np.array([0.0, 0.0, 1.0])
        axis = np.cross(z, view)
        if np.linalg.norm(axis) > 0:
            g = rotation_matrix(axis, math.asin(np.linalg.norm(axis))) @ g
    return g


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi / 2) % math.pi - math.pi / 2)


def check_against(measured, truth: dict, *, check_angle: bool) -> None:
    cx, cy, a, b, theta = measured
    assert abs(cx - truth["cx"]) < 0.2 and abs(cy - truth["cy"]) < 0.2
    assert abs(a - truth["a"]) < 0.2 and abs(b - truth["b"]) < 0.2
    if check_angle:
        assert math.degrees(angle_diff(theta, truth["theta"])) < 0.3


def rim_and_inner(g, c, camera, coin=FLAT):
    """Moments of the rendered rim (silhouette) and inner disk, and the truth."""
    uniform = RenderParams(face_grey=BLACK, inner_grey=BLACK, rim_ambient=BLACK,
                           rim_grey=BLACK)
    img, _ = render_pose(g, c, coin=coin, camera=camera, render=uniform)
    rim = moments_ellipse((BG - img) / (BG - BLACK))
    painted = RenderParams()
    img2, alpha = render_pose(g, c, coin=coin, camera=camera, render=painted)
    inner = moments_ellipse(np.clip((img2 - BLACK) / (WHITE - BLACK), 0, 1) * (alpha > 0.999))
    return rim, inner, pose_truth(g, c, coin=coin, camera=camera, render=painted)


@pytest.mark.parametrize("beta", BETAS)
def test_orthographic_flat_coin_matches_truth(beta):
    camera = CameraParams()
    c = np.array([3.3, -2.1, 0.0]) + camera.target
    for theta in THETAS:
        rim, inner, truth = rim_and_inner(pose_for(theta, beta), c, camera)
        assert truth["rim"]["b"] / truth["rim"]["a"] == pytest.approx(math.cos(beta), abs=1e-12)
        if beta > 0:
            assert math.degrees(angle_diff(truth["rim"]["theta"], theta)) < 1e-9
        check_against(rim, truth["rim"], check_angle=beta > 0)
        check_against(inner, truth["inner"], check_angle=beta > 0)


@pytest.mark.parametrize("beta", BETAS)
def test_perspective_flat_coin_matches_the_conic_projection(beta):
    camera = CameraParams(projection="perspective", distance_mm=250.0)
    c = np.array([40.3, -22.1, -250.0])  # off axis: the line of sight is tilted by ~10°
    view = -c / np.linalg.norm(c)
    for theta in THETAS:
        rim, inner, truth = rim_and_inner(pose_for(theta, beta, view), c, camera)
        check_against(rim, truth["rim"], check_angle=beta > 0)
        check_against(inner, truth["inner"], check_angle=beta > 0)


def test_non_square_pixels_stretch_the_truth_and_the_image():
    camera = CameraParams(pixel_aspect=1.25)
    g = pose_for(0.0, 0.0)  # face-on: a circle in mm, an ellipse in px
    rim, _, truth = rim_and_inner(g, camera.target, camera)
    r = US_HALF_DOLLAR.radius_mm * camera.scale_px_per_mm
    assert truth["rim"]["a"] == pytest.approx(1.25 * r, rel=1e-12)
    assert truth["rim"]["b"] == pytest.approx(r, rel=1e-12)
    assert truth["rim"]["theta"] == pytest.approx(math.pi / 2, abs=1e-12)
    check_against(rim, truth["rim"], check_angle=True)


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_truth_ellipses_pass_through_the_projected_circle(projection, rng):
    """Independent construction: project sampled circle points, check the ellipse equation."""
    camera = CameraParams(projection=projection, distance_mm=300.0)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        if abs(n[2]) < 0.3:
            continue
        c = camera.target + rng.uniform(-30, 30, 3)
        e = camera.circle_ellipse(c, n, 12.0)
        u = np.array([1.0, 0.0, 0.0]) - n[0] * n
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        t = np.linspace(0, 2 * math.pi, 90, endpoint=False)
        pts = c + 12.0 * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)
        uv = camera.project(pts)
        ct, st = math.cos(e.theta), math.sin(e.theta)
        du, dv = uv[:, 0] - e.cx, uv[:, 1] - e.cy
        x, y = du * ct + dv * st, -du * st + dv * ct
        assert np.max(np.abs((x / e.a) ** 2 + (y / e.b) ** 2 - 1)) < 1e-9
        assert e.a >= e.b > 0 and 0 <= e.theta < math.pi


def test_private_conic_conversion_agrees_with_the_geometry_core(rng):
    camera = CameraParams(projection="perspective", distance_mm=300.0)
    for _ in range(10):
        n = rng.normal(size=3)
        n[2] = abs(n[2]) + 0.5
        n /= np.linalg.norm(n)
        e1 = np.cross(n, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        c = camera.target + rng.uniform(-30, 30, 3)
        q = _circle_conic(camera._homography(c, e1, np.cross(n, e1), 15.0))
        mine = _conic_to_ellipse(q)
        theirs = Ellipse.from_conic(np.array([q[0, 0], 2 * q[0, 1], q[1, 1], 2 * q[0, 2],
                                              2 * q[1, 2], q[2, 2]]))
        assert np.allclose(mine[:4], [theirs.cx, theirs.cy, theirs.a, theirs.b], atol=1e-8)
        assert angle_diff(mine[4], theirs.theta) < 1e-8


@pytest.mark.parametrize("beta_deg", [30.0, 60.0, 80.0, 88.0, 90.0])
def test_thick_coin_silhouette_minor_axis(beta_deg):
    """Silhouette half-width along the minor axis ≈ a·cos β + (h/2)·sin β·s (docs/conventions.md
    §2)."""
    camera = CameraParams()
    s = camera.scale_px_per_mm
    coin = US_HALF_DOLLAR
    beta = math.radians(beta_deg)
    theta = math.radians(25.0)
    g = pose_for(theta, beta)
    c = camera.target
    uniform = RenderParams(face_grey=BLACK, inner_grey=BLACK, rim_ambient=BLACK, rim_grey=BLACK)
    img, _ = render_pose(g, c, coin=coin, camera=camera, render=uniform)
    w = (BG - img) / (BG - BLACK)
    truth = pose_truth(g, c, coin=coin, camera=camera, render=uniform)
    a = truth["rim"]["a"]
    expected = a * math.cos(beta) + 0.5 * coin.thickness_mm * math.sin(beta) * s
    # The coverage profile along the minor axis through the centre; 50% crossings.
    cu, cv = camera.project(c)
    m = np.array([math.sin(theta), -math.cos(theta)])  # the minor axis in the image
    r = np.linspace(-expected - 4, expected + 4, 4001)
    prof = cv2.remap(w.astype(np.float32), (cu + r * m[0]).astype(np.float32)[None, :],
                     (cv + r * m[1]).astype(np.float32)[None, :], cv2.INTER_LINEAR)[0]
    inside = np.nonzero(prof > 0.5)[0]
    lo, hi = inside[0], inside[-1]

    def cross(i0, i1):  # linear interpolation of the 0.5 crossing between samples
        return r[i0] + (0.5 - prof[i0]) * (r[i1] - r[i0]) / (prof[i1] - prof[i0])

    half = 0.5 * (cross(hi, hi + 1) - cross(lo - 1, lo))
    assert half == pytest.approx(expected, abs=0.2)
    assert truth["visible_face"] == ("edge" if beta_deg >= 88 else "heads")


def test_edge_on_flat_coin_is_invisible_and_truth_says_edge():
    camera = CameraParams()
    g = pose_for(0.4, math.pi / 2)
    _, alpha = render_pose(g, camera.target, coin=FLAT, camera=camera, render=RenderParams())
    assert alpha.sum() < 1.0
    truth = pose_truth(g, camera.target, coin=FLAT, camera=camera, render=RenderParams())
    assert truth["visible_face"] == "edge"
    assert truth["rim"]["b"] == pytest.approx(0.0, abs=1e-9)


def test_tails_face_black_or_painted():
    camera = CameraParams()
    g = pose_for(0.0, math.pi)  # tails toward the camera
    black, _ = render_pose(g, camera.target, coin=FLAT, camera=camera, render=RenderParams())
    painted, alpha = render_pose(g, camera.target, coin=FLAT, camera=camera,
                                 render=RenderParams(tails="painted", marker=True))
    unmarked, _ = render_pose(g, camera.target, coin=FLAT, camera=camera,
                              render=RenderParams(tails="painted"))
    cu, cv = (int(np.rint(x)) for x in camera.project(camera.target))
    assert black[cv, cu] == BLACK and painted[cv, cu] == WHITE
    assert np.array_equal(painted, unmarked)  # the marker is on heads only
    r_inner = 0.5 * FLAT.radius_mm * camera.scale_px_per_mm
    white_area = np.sum((painted - BLACK) / (WHITE - BLACK) * (alpha > 0.999))
    assert white_area == pytest.approx(math.pi * r_inner**2, rel=0.005)
    assert black.max() <= BG  # black tails: nothing whiter than the background
    truth = pose_truth(g, camera.target, coin=FLAT, camera=camera,
                       render=RenderParams(tails="painted"))
    assert truth["visible_face"] == "tails" and truth["inner_tails"] is not None


def test_marker_is_drawn_where_truth_says(rng):
    frames, truth = render_toss(TossParams(n_frames=40), render=RenderParams(marker=True))
    seen = 0
    for frame, rec in zip(frames, truth["frames"]):
        if rec["visible_face"] == "heads" and rec["rim"]["b"] / rec["rim"]["a"] > 0.6:
            u, v = (int(np.rint(x)) for x in rec["marker_uv"])
            assert abs(int(frame[v, u]) - 128) <= 2
            seen += 1
    assert seen >= 3


def test_same_seed_same_bytes_different_seed_different_noise():
    toss = TossParams(n_frames=5)
    rp = RenderParams(noise_sigma=2.0, background="textured", marker=True)
    f1, t1 = render_toss(toss, render=rp, seed=7)
    f2, t2 = render_toss(toss, render=rp, seed=7)
    f3, _ = render_toss(toss, render=rp, seed=8)
    for a, b in zip(f1, f2):
        assert cv2.imencode(".png", a)[1].tobytes() == cv2.imencode(".png", b)[1].tobytes()
    assert t1 == t2
    assert all(np.any(a != c) for a, c in zip(f1, f3))


def test_noise_has_the_requested_sigma():
    camera = CameraParams()
    frames, _ = render_toss(TossParams(n_frames=3), camera, RenderParams(noise_sigma=3.0),
                            seed=1)
    clean, _ = render_toss(TossParams(n_frames=3), camera, RenderParams(), seed=1)
    diff = np.concatenate([(f.astype(float) - c).ravel() for f, c in zip(frames, clean)])
    assert diff.std() == pytest.approx(3.0, rel=0.03)
    assert abs(diff.mean()) < 0.05


@pytest.mark.parametrize("kind", ["flat", "gradient", "textured"])
def test_backgrounds_are_light(kind, rng):
    camera = CameraParams()
    bg = make_background(camera, RenderParams(background=kind), rng)
    assert bg.shape == (240, 320)
    assert bg.min() >= 170 and bg.max() <= 230
    if kind != "flat":
        assert bg.max() - bg.min() > 30


def test_motion_blur_spreads_edges_and_keeps_area():
    toss = TossParams(n_frames=12)
    sharp, _ = render_toss(toss)
    blurred, truth = render_toss(toss, render=RenderParams(blur=0.5))
    assert all(rec["n_subframes"] > 1 for rec in truth["frames"])
    for s, b in zip(sharp, blurred):
        mid_s = np.sum((s > 60) & (s < 180))
        mid_b = np.sum((b > 60) & (b < 180))
        assert mid_b > mid_s
        # The coin's image area is kept (the motion within an exposure is small).
        dark_s = np.sum(200.0 - s)
        dark_b = np.sum(200.0 - b.astype(float))
        assert dark_b == pytest.approx(dark_s, rel=0.03)


def test_occluder_enters_and_is_recorded():
    toss = TossParams(n_frames=40)
    frames, truth = render_toss(toss, render=RenderParams(occluder=True, occluder_start=0.3,
                                                          occluder_duration=0.3))
    occluded = [rec["occluded"] for rec in truth["frames"]]
    assert not any(occluded[:10]) and all(occluded[-8:])
    last = frames[-1]
    assert np.sum(np.abs(last.astype(int) - 140) <= 8) > 1000  # a big grey hand
    assert np.sum(np.abs(frames[0].astype(int) - 140) <= 8) < 100  # edge pixels only


def test_leave_frame_and_frames_in_view():
    toss = TossParams(n_frames=60)
    camera = CameraParams()
    assert frames_in_view(toss, camera).all()
    leaving = leaving_toss(toss, camera)
    inside = frames_in_view(leaving, camera)
    frames, truth = render_toss(leaving, camera)
    recs = truth["frames"]
    assert inside[0] and not inside[-1]
    assert [r["in_frame"] for r in recs] == inside.tolist()
    assert not recs[-1]["visible"]
    assert np.all(frames[-1] == 200)
    us = [r["centre_px"][0] for r in recs]
    assert abs(us[0] - 159.5) < 1.0 and np.all(np.diff(us) > 0)


def test_truth_follows_the_motion_and_projection():
    toss = TossParams(n_frames=30, psi=1.2)
    camera = CameraParams(roll=math.radians(10.0))
    _, truth = render_toss(toss, camera, RenderParams(marker=True))
    motion = camera_motion(toss, camera)
    assert truth["motion"]["psi"] == pytest.approx(1.2, abs=1e-12)
    assert np.allclose(truth["motion"]["up"], [-math.sin(0.1745329), math.cos(0.1745329), 0],
                       atol=1e-6)
    for rec in truth["frames"]:
        t = rec["t_flight"]
        assert rec["t"] == pytest.approx(rec["frame"] / toss.fps, abs=1e-15)
        n = np.array(rec["normal"])
        assert np.allclose(n, motion.normal(t), atol=1e-15)
        assert float(n @ motion.m_hat) == pytest.approx(math.cos(1.2), abs=1e-12)
        # Orthographic: the rim's b/a is |N_Z|, its minor axis along N's image.
        assert rec["rim"]["b"] / rec["rim"]["a"] == pytest.approx(abs(n[2]), abs=1e-9)
        face = rec["visible_face"]
        assert face == "edge" or (face == "heads") == (n[2] > 0)
        assert np.allclose(rec["centre_px"], [rec["rim"]["cx"], rec["rim"]["cy"]], atol=1e-9)


def test_sixteen_bit_frames():
    toss = TossParams(n_frames=3)
    f8, _ = render_toss(toss)
    f16, _ = render_toss(toss, render=RenderParams(bit_depth=16))
    assert f16[0].dtype == np.uint16 and f8[0].dtype == np.uint8
    assert np.max(np.abs(f16[1].astype(float) / 257.0 - f8[1])) <= 0.5 + 1e-9


def test_perspective_toss_renders_and_rejects_a_camera_inside_the_flight():
    camera = CameraParams(projection="perspective", distance_mm=400.0)
    frames, truth = render_toss(TossParams(n_frames=5, velocity_mm_s=(200.0, 0.0, 0.0)),
                                camera)
    assert truth["camera"]["focal_px"] == pytest.approx(camera.scale_px_per_mm * 400.0)
    assert len(frames) == 5
    with pytest.raises(ValueError):
        render_toss(TossParams(n_frames=5), CameraParams(projection="perspective",
                                                         distance_mm=20.0))


@pytest.mark.parametrize("bad", [dict(blur=1.5), dict(noise_sigma=-1.0), dict(supersample=0),
                                 dict(tails="red"), dict(inner_disk_ratio=1.0),
                                 dict(bit_depth=12), dict(background="stars")])
def test_bad_render_params(bad):
    with pytest.raises(ValueError):
        RenderParams(**bad)
