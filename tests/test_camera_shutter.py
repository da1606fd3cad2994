"""The rolling-shutter correction against an exact sheared outline (no rendering)."""

import math

import numpy as np
import pytest

from coinvision.camera.lens import RollingShutter
from coinvision.camera.shutter import (
    ShutterCorrection,
    _conic_rms,
    _fit_ellipse,
    _rotations,
    centre_track,
    fit_rotation,
    resolve_mirror,
)
from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse
from coinvision.geometry.ellipse_model import EllipseFit
from coinvision.measure.types import FrameMeasurement

H, READOUT, S = 480, 0.004, 3.6          # rows, s, px/mm
AXIS = np.array([0.9, 0.35, -0.2]) / np.linalg.norm([0.9, 0.35, -0.2])
OMEGA = 2 * math.pi * 38.0
N0 = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
VEL = np.array([400.0, -900.0])          # px/s of the centre
C0 = np.array([300.0, 200.0])            # px at t = 0


def _centre(t):
    return C0 + np.outer(np.atleast_1d(t), VEL)


def _seen(t_k, radius=15.0, n=400, offset=0.0):
    """Points of a circle (plane normal N(t), centre track above; displaced by ``offset`` mm
    along N) each seen at its row's time t_k + READOUT·v/(H − 1): the exact rolling-shutter
    outline."""
    e1 = np.cross([1.0, 0, 0], N0)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(N0, e1)
    phi = np.linspace(0, 2 * math.pi, n, endpoint=False)
    body = radius * (np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2)) + offset * N0
    t = np.full(n, t_k)
    for _ in range(50):                  # the row a point is seen in sets when it is seen
        p3 = np.einsum("nij,nj->ni", _rotations(AXIS, OMEGA * t), body)
        uv = _centre(t) + S * np.column_stack((p3[:, 0], -p3[:, 1]))
        t = t_k + READOUT * uv[:, 1] / (H - 1)
    return uv


def _correction(t_k):
    poly = np.array([[0.0, VEL[0], C0[0]], [0.0, VEL[1], C0[1]]])
    corr = ShutterCorrection(RollingShutter(READOUT, H), AXIS, OMEGA, {0: t_k}, poly, {0: N0},
                             S, 0.0, min_cos=0.0)
    n_ref = _rotations(AXIS, np.array([OMEGA * corr.ref_time(0)]))[0] @ N0
    return ShutterCorrection(RollingShutter(READOUT, H), AXIS, OMEGA, {0: t_k}, poly,
                             {0: n_ref}, S, 0.0, min_cos=0.0), n_ref


def test_correction_maps_the_sheared_outline_onto_the_ellipse_at_the_reference_time():
    seen = _seen(0.0)
    corr, n_ref = _correction(0.0)
    mapped = corr(seen, 0, "rim_mid")
    assert _conic_rms(seen) > 0.3                       # px: sheared, not an ellipse
    assert _conic_rms(mapped) < 1e-6                    # px: the exact conic
    # and it is the circle's image at t_ref: its b/a is |N_Z(t_ref)|
    e = _fit_ellipse(mapped)
    assert abs(e.b / e.a - abs(n_ref[2])) < 1e-6
    t_ref = corr.ref_time(0)
    assert np.allclose((e.cx, e.cy), _centre(t_ref)[0], atol=1e-6)


@pytest.mark.slow
def test_fit_rotation_recovers_the_rotation_up_to_the_orthographic_mirror():
    frame_t = {k: k / 240 for k in range(6)}
    poly = np.array([[0.0, VEL[0], C0[0]], [0.0, VEL[1], C0[1]]])
    pts, planes = {}, {}
    for k, t_k in frame_t.items():
        seen = _seen(t_k)
        pts[k] = (seen, "rim_mid")
        e = _fit_ellipse(seen)
        planes[k] = normal_candidates_array(min(e.b / e.a, 1), e.theta)[0][:2]
    axis, omega, _ = fit_rotation(pts, frame_t, poly, planes, OMEGA,
                                  shutter=RollingShutter(READOUT, H), scale_px_per_mm=S,
                                  half_thickness_mm=0.0, n_directions=48)
    mirror = np.array([-AXIS[0], -AXIS[1], AXIS[2]])   # the same images under orthography
    err = min(np.degrees(np.arccos(np.clip(axis @ a, -1, 1))) for a in (AXIS, mirror))
    # deg: exact outlines, the planes carried to their fixed point; Nelder–Mead stops at
    # 1e-4 rad (0.006°) of the direction (it was 1–3° with the sheared outlines' planes)
    assert err < 0.05 and omega == OMEGA


def test_centre_track_leaves_out_a_frame_that_took_another_object_for_the_coin():
    t = np.arange(20) / 240
    u, v = 300 + 1200 * t, 200 - 900 * t + 17000 * t * t
    rng = np.random.default_rng(1)
    ms = []
    for k in range(20):
        du, dv = rng.normal(0, 1.5, 2)           # px: sheared centres' scatter about the track
        if k == 9:
            du, dv = -155.0, 145.0               # another object, measured as the coin
        e = Ellipse(u[k] + du, v[k] + dv, 55.0, 40.0, 0.3)
        ms.append(FrameMeasurement(k, t[k], rim=EllipseFit(e, 0.5, np.eye(5), 300, "direct")))
    poly, scale = centre_track(ms, 15.3)
    err = np.hypot(np.polyval(poly[0], t) - u, np.polyval(poly[1], t) - v)
    # px: 19 centres of σ = 1.5 px fix a quadratic to ≈ 1.5·sqrt(3/19) ≈ 0.6 px; the outlier
    # left in moved it by ≈ 10 px
    assert err.max() < 1.5
    assert scale == pytest.approx(55.0 / 15.3)


def test_resolve_mirror_chooses_the_rotation_that_keeps_the_painted_disk_on_the_near_face():
    half_h = 1.0                                 # mm: the painted disk's offset along N
    frame_t, inner, rim = {}, {}, {}
    for k in range(24):
        t_k = k / 2400
        n_k = _rotations(AXIS, np.array([OMEGA * t_k]))[0] @ N0
        if n_k[2] < 0.3 or math.hypot(n_k[0], n_k[1]) < 0.3:
            continue                             # the painted face toward the camera, tilted
        frame_t[k] = t_k
        inner[k] = _seen(t_k, radius=7.5, offset=half_h)
        rim[k] = _seen(t_k)                      # the mid-plane (its centre: the coin's)
    assert len(frame_t) >= 3
    poly = np.array([[0.0, VEL[0], C0[0]], [0.0, VEL[1], C0[1]]])
    shutter = RollingShutter(READOUT, H)
    corr = ShutterCorrection(shutter, AXIS, OMEGA, frame_t, poly, {}, S, half_h)
    flip = np.array([-1.0, -1.0, 1.0])
    true_planes = {k: _rotations(AXIS, np.array([OMEGA * corr.ref_time(k)]))[0] @ N0
                   for k in frame_t}
    kw = {"shutter": shutter, "scale_px_per_mm": S, "half_thickness_mm": half_h}
    for axis, planes in ((AXIS, true_planes),
                         (AXIS * flip, {k: n * flip for k, n in true_planes.items()})):
        got, normals, score = resolve_mirror(axis, OMEGA, planes, inner, rim, frame_t, poly,
                                             **kw)
        assert np.allclose(got, AXIS)
        # the disk is carried to its true place: its conic is exact (px) and the planes true
        assert score > 0
        for k, n in normals.items():
            assert np.degrees(np.arccos(min(1.0, n @ true_planes[k]))) < 0.01
            mapped = ShutterCorrection(shutter, got, OMEGA, frame_t, poly, normals, S, half_h,
                                       min_cos=0.0)(inner[k], k, "inner")
            assert _conic_rms(mapped) < 1e-3
