"""Per-frame measurement on anti-aliased test images with known ellipses.

The images are drawn here (8×8 supersampled area coverage of each ellipse, so the edges are
exact to 1/64 px²): a black coin (30) with a concentric white disk (235, ratio 0.5) and a
mid-grey marker dot (128, radius 0.1ρ at 0.75ρ) on a light gradient background (~200), mild
Gaussian blur, noise σ = 2 — zero thickness, orthographic.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse
from coinvision.measure import MeasureConfig, measure_frame, measure_frames, measurements_table
from coinvision.measure.frame import midplane_points
from coinvision.measure.subpixel import ellipse_normals, ellipse_residuals, refine_edge_points

THIN = MeasureConfig(coin_thickness_ratio=0.0)
PAPER = MeasureConfig(subpixel=False, fit_method="direct", coin_thickness_ratio=0.0)


def coverage(shape, cx, cy, a, b, theta, ss=8):
    """Fraction of each pixel inside the ellipse (ss x ss supersampling)."""
    h, w = shape
    out = np.zeros(shape, np.float64)
    r = max(a, b) + 1
    u0, u1 = max(math.floor(cx - r), 0), min(math.ceil(cx + r) + 1, w)
    v0, v1 = max(math.floor(cy - r), 0), min(math.ceil(cy + r) + 1, h)
    if u0 >= u1 or v0 >= v1:
        return out
    off = (np.arange(ss) + 0.5) / ss - 0.5
    uu = (np.arange(u0, u1)[:, None] + off[None, :]).ravel()
    vv = (np.arange(v0, v1)[:, None] + off[None, :]).ravel()
    U, V = np.meshgrid(uu - cx, vv - cy)
    c, s = math.cos(theta), math.sin(theta)
    x = c * U + s * V
    y = -s * U + c * V
    inside = (x / a) ** 2 + (y / b) ** 2 <= 1.0
    cov = inside.reshape(v1 - v0, ss, u1 - u0, ss).mean(axis=(1, 3))
    out[v0:v1, u0:u1] = cov
    return out

def draw_coin(shape=(240, 320), cx=160.0, cy=120.0, a=40.0, b=20.0, theta=0.3, *,
              inner_ratio=0.5, marker_phi=0.7, heads=True, noise=2.0, blur=0.7, rng=None,
              coin=30.0, white=235.0, marker=128.0, bg=200.0, gradient=20.0):
    w = shape[1]
    u = np.arange(w)[None, :]
    img = np.full(shape, bg, np.float64) + gradient * (u / w - 0.5)
    img = img + (coin - img) * coverage(shape, cx, cy, a, b, theta)
    if heads:
        img += (white - coin) * coverage(shape, cx, cy, inner_ratio * a, inner_ratio * b, theta)
        if marker_phi is not None:
            c, s = math.cos(theta), math.sin(theta)
            mx = 0.75 * (a * math.cos(marker_phi) * c - b * math.sin(marker_phi) * s)
            my = 0.75 * (a * math.cos(marker_phi) * s + b * math.sin(marker_phi) * c)
            img += (marker - coin) * coverage(shape, cx + mx, cy + my, 0.1 * a, 0.1 * b, theta)
    if blur:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise:
        img = img + (rng or np.random.default_rng(0)).normal(0, noise, shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def marker_truth(cx, cy, a, b, theta, phi):
    c, s = math.cos(theta), math.sin(theta)
    return (cx + 0.75 * (a * math.cos(phi) * c - b * math.sin(phi) * s),
            cy + 0.75 * (a * math.cos(phi) * s + b * math.sin(phi) * c))


def _angle_diff(x, y):
    return (x - y + math.pi / 2) % math.pi - math.pi / 2


def _baseline(img):
    """cv2.fitEllipse on the pixel-level cv2.findContours outline (the comparison)."""
    _, bi = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(bi, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    (cx, cy), (w, h), _ = cv2.fitEllipse(max(cs, key=cv2.contourArea))
    return cx, cy, min(w, h) / max(w, h)


@pytest.fixture(scope="module")
def sweep():
    """32 frames: θ over 0…180°, b/a over 0.15…1, coin 60–120 px across; errors of ours and
    of the baseline."""
    rng = np.random.default_rng(4)
    rows = []
    for k in range(32):
        theta = math.pi * k / 31 * 0.999
        ratio = 0.15 + 0.85 * ((k * 7) % 32) / 31
        a = 30 + 30 * ((k * 13) % 32) / 31
        cx, cy = 160 + rng.uniform(-15, 15), 120 + rng.uniform(-10, 10)
        img = draw_coin(cx=cx, cy=cy, a=a, b=a * ratio, theta=theta, rng=rng,
                        marker_phi=rng.uniform(0, 2 * math.pi))
        m = measure_frame(img, THIN)
        assert m.usable and m.inner is not None, m.reason
        r, q = m.rim.ellipse, m.inner.ellipse
        bx, by, bratio = _baseline(img)
        rows.append(dict(theta=theta, ratio=ratio,
                         rim_c=math.hypot(r.cx - cx, r.cy - cy), rim_r=r.b / r.a - ratio,
                         rim_a=r.a - a, rim_th=_angle_diff(r.theta, theta),
                         in_c=math.hypot(q.cx - cx, q.cy - cy), in_r=q.b / q.a - ratio,
                         in_a=q.a - 0.5 * a, in_th=_angle_diff(q.theta, theta),
                         base_c=math.hypot(bx - cx, by - cy), base_r=bratio - ratio))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_rim_and_inner_accuracy(sweep):
    s = sweep
    assert np.median(s["rim_c"]) <= 0.1
    assert np.median(np.abs(s["rim_r"])) <= 0.002
    assert np.median(s["in_c"]) <= 0.1
    assert np.median(np.abs(s["in_r"])) <= 0.002
    # no half-pixel shrink: what is left is the blur's pull on a convex edge, σ²·κ/2 inward
    # (σ² ≈ 0.74 px² here, κ up to a/b² at the ends of the major axis): a few hundredths
    assert -0.06 < np.median(s["rim_a"]) < 0
    assert -0.06 < np.median(s["in_a"]) < 0


def test_at_least_twice_better_than_pixel_contours(sweep):
    s = sweep
    base_c, base_r = np.median(s["base_c"]), np.median(np.abs(s["base_r"]))
    for c, r in (("rim_c", "rim_r"), ("in_c", "in_r")):
        assert 2 * np.median(s[c]) <= base_c
        assert 2 * np.median(np.abs(s[r])) <= base_r


def test_theta_convention_over_the_sweep(sweep):
    """θ ∈ [0, π) from +u toward +v, matching the drawn angle wherever the axes differ."""
    tilted = sweep["ratio"] < 0.9
    assert np.all(np.abs(sweep["rim_th"][tilted]) < math.radians(0.5))
    assert np.all(np.abs(sweep["in_th"][tilted]) < math.radians(1.0))


@pytest.mark.parametrize("theta_deg", [0.0, 45.0, 90.0, 135.0, 179.9])
def test_paper_pipeline_shrinks_and_ours_does_not(rng, theta_deg):
    """Pixel contours sit ≈ 0.47 px inside the edge (docs/conventions.md §6); sub-pixel edges do
    not."""
    img = draw_coin(a=40, b=20, theta=math.radians(theta_deg), rng=rng)
    ours, paper = measure_frame(img, THIN).rim.ellipse, measure_frame(img, PAPER).rim.ellipse
    assert abs(ours.a - 40) < 0.05 and abs(ours.b - 20) < 0.05
    assert 0.2 < 40 - paper.a < 0.8 and 0.2 < 20 - paper.b < 0.8
    assert 0 <= ours.theta < math.pi


def test_marker_position(rng):
    for phi in (0.0, 1.3, 2.9, 4.4):
        img = draw_coin(a=45, b=27, theta=0.8, marker_phi=phi, rng=rng)
        m = measure_frame(img, THIN)
        mu, mv = marker_truth(160, 120, 45, 27, 0.8, phi)
        assert m.marker_uv is not None
        assert math.hypot(m.marker_uv[0] - mu, m.marker_uv[1] - mv) < 0.15
        assert m.heads_visible is True


def test_tails_face_no_inner_no_marker(rng):
    m = measure_frame(draw_coin(heads=False, rng=rng), THIN)
    assert m.usable
    assert "inner_missing" in m.flags
    assert m.inner is None and m.marker_uv is None
    assert m.heads_visible is False


def test_missing_coin(rng):
    m = measure_frame(draw_coin(a=1e-3, b=1e-3, rng=rng), THIN)
    assert m.flags == {"no_coin"} and m.rim is None and not m.usable


@pytest.mark.parametrize(("cx", "cy"), [(25.0, 120.0), (300.0, 120.0), (160.0, 10.0),
                                        (160.0, 235.0)])
def test_border_touching_coin(rng, cx, cy):
    m = measure_frame(draw_coin(cx=cx, cy=cy, rng=rng), THIN)
    assert m.flags == {"touches_border"} and m.rim is None and m.inner is None


@pytest.mark.parametrize(("outline", "t_deg", "radius"),
                         [("rim", 20.0, 12.0), ("rim", 200.0, 6.0), ("rim", 100.0, 4.0),
                          ("inner", 50.0, 5.0), ("inner", 270.0, 3.0)])
def test_occluded_coin_is_flagged_not_fitted(rng, outline, t_deg, radius):
    """A mid-grey blob centred on the rim's outline (the frame is rejected) or on the painted
    disk's (the disk is dropped)."""
    a, b, th = 40.0, 20.0, 0.3
    img = draw_coin(a=a, b=b, theta=th, rng=rng, marker_phi=None).astype(float)
    k = 1.0 if outline == "rim" else 0.5
    t = math.radians(t_deg)
    bu = 160 + k * (a * math.cos(t) * math.cos(th) - b * math.sin(t) * math.sin(th))
    bv = 120 + k * (a * math.cos(t) * math.sin(th) + b * math.sin(t) * math.cos(th))
    vv, uu = np.mgrid[:240, :320]
    img[(uu - bu) ** 2 + (vv - bv) ** 2 < radius ** 2] = 128
    m = measure_frame(img.astype(np.uint8), THIN)
    if outline == "rim":
        assert m.flags == {"occluded_or_poor_fit"}
        assert m.rim is None and m.inner is None and m.reason
    else:
        assert m.usable and "inner_missing" in m.flags and m.inner is None
        assert "inner" in m.reason


def test_unreadable():
    m = measure_frame(None)
    assert m.flags == {"unreadable"} and not m.usable


@pytest.mark.parametrize(("ratio", "flag"), [(0.08, "edge_on"), (0.995, "face_on"),
                                             (0.6, None)])
def test_edge_on_and_face_on_flags(rng, ratio, flag):
    m = measure_frame(draw_coin(a=40, b=40 * ratio, theta=1.1, rng=rng), THIN)
    assert m.usable
    assert ({flag} if flag else set()) == m.flags & {"edge_on", "face_on"}


def test_input_types_agree(rng):
    img = draw_coin(a=40, b=25, theta=2.0, rng=rng)
    ref = measure_frame(img, THIN).rim.ellipse
    for other in (img.astype(np.uint16) * 257, img.astype(np.float32) / 255.0,
                  cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)):
        e = measure_frame(other, THIN).rim.ellipse
        assert np.allclose([e.cx, e.cy, e.a, e.b], [ref.cx, ref.cy, ref.a, ref.b], atol=2e-3)


def test_adaptive_threshold_under_uneven_light(rng):
    """A strong gradient (background 80…250): the global threshold cuts the background."""
    img = draw_coin(cx=200, a=35, b=20, theta=0.4, rng=rng, bg=165.0, gradient=170.0)
    otsu = measure_frame(img, THIN)
    adaptive = measure_frame(img, MeasureConfig(threshold="adaptive", coin_thickness_ratio=0))
    assert adaptive.usable, adaptive.reason
    e = adaptive.rim.ellipse
    assert math.hypot(e.cx - 200, e.cy - 120) < 0.1 and abs(e.b / e.a - 20 / 35) < 0.003
    assert otsu.usable  # the local edge levels make the global threshold work here too


def test_measure_frames_and_table(rng):
    frames = [SimpleNamespace(index=i, t=i / 600, image=draw_coin(a=40, b=20, rng=rng),
                              source=f"f{i}.png", error=None) for i in range(2)]
    frames.append(SimpleNamespace(index=2, t=2 / 600, image=None, source="f2.png",
                                  error="truncated"))
    frames.append(SimpleNamespace(index=3, t=3 / 600, image=draw_coin(heads=False, rng=rng),
                                  source="f3.png", error=None))
    ms = measure_frames(frames, THIN)
    assert [m.frame for m in ms] == [0, 1, 2, 3]
    assert ms[2].flags == {"unreadable"} and "f2.png" in ms[2].reason
    df = measurements_table(ms, coin_thickness_ratio=0.0)
    assert list(df["frame"]) == [0, 1, 2, 3]
    assert list(df["used"]) == [True, True, False, True]
    assert df.loc[2, "flags"] == "unreadable" and np.isnan(df.loc[2, "rim_a"])
    assert df.loc[3, "flags"] == "inner_missing" and np.isnan(df.loc[3, "inner_a"])
    assert np.isnan(df.loc[3, "cal_offset_px"]) and df.loc[0, "cal_offset_px"] < 0.1
    assert df.loc[0, "cal_major_ratio"] == pytest.approx(0.5, abs=0.003)
    assert df.loc[0, "rim_a"] == pytest.approx(40, abs=0.05)
    assert df.loc[0, "rim_se_ratio"] > 0 and df.loc[0, "rim_se_theta"] > 0
    for col in ("rim_cx", "rim_cy", "rim_a", "rim_b", "rim_theta", "inner_cx", "inner_cy",
                "inner_a", "inner_b", "inner_theta", "t", "flags", "used"):
        assert col in df.columns
    assert measurements_table([]).empty


@pytest.mark.parametrize("nz", [0.97, 0.8, 0.5, 0.3, 0.16])
@pytest.mark.parametrize("az_deg", [0.0, 60.0, 90.0, 155.0])
def test_midplane_points_recover_the_midplane_ellipse(nz, az_deg):
    """The silhouette of a thick coin (convex hull of its two face circles, projected) maps
    back onto the mid-plane circle's ellipse."""
    rho, h, s = 15.3, 2.15, 3.0
    az = math.radians(az_deg)
    n = np.array([math.sqrt(1 - nz * nz) * math.cos(az), math.sqrt(1 - nz * nz) * math.sin(az),
                  nz])
    e1 = np.cross(n, [0.0, 0.0, 1.0]) if nz < 0.999 else np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    phi = np.linspace(0, 2 * np.pi, 2000, endpoint=False)

    def circle(z):
        p = z * n + rho * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        return np.column_stack((100 + s * p[:, 0], 100 - s * p[:, 1]))

    hull = cv2.convexHull(np.vstack((circle(h / 2), circle(-h / 2))).astype(np.float32))
    sil = hull[:, 0, :].astype(float)
    mid = Ellipse(100.0, 100.0, s * rho, s * rho * nz, (math.atan2(-e1[1], e1[0]) if False
                                                      else 0.0))
    # the mid-plane ellipse's true parameters: fit the exact projected mid circle
    (cx, cy), (w, hh), ang = cv2.fitEllipseDirect(circle(0.0).astype(np.float32))
    mid = Ellipse(cx, cy, max(w, hh) / 2, min(w, hh) / 2,
                  math.radians(ang + (90 if hh > w else 0)) % math.pi)
    e = Ellipse(*[float(x) for x in (cx + 0.3, cy - 0.2, mid.a * 1.03, mid.b * 1.1,
                                     mid.theta)])
    for _ in range(5):
        q = midplane_points(sil, e, h / (2 * rho))
        (qx, qy), (w, hh), ang = cv2.fitEllipse(q.astype(np.float32))
        e = Ellipse(qx, qy, max(w, hh) / 2, min(w, hh) / 2,
                    math.radians(ang + (90 if hh > w else 0)) % math.pi)
    assert math.hypot(e.cx - mid.cx, e.cy - mid.cy) < 0.02
    assert e.a == pytest.approx(mid.a, abs=0.05)
    assert e.b / e.a == pytest.approx(mid.b / mid.a, abs=0.002)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 90.0, 123.0, 180.0, 270.0])
@pytest.mark.parametrize("blur", [0.7, 1.2])
def test_refine_edge_points_on_a_straight_edge(rng, angle_deg, blur):
    """A straight anti-aliased, blurred step edge at known sub-pixel positions. Linear
    interpolation of the pixels leaves a phase-dependent error (largest on axis-aligned edges,
    a few hundredths of a pixel) that averages out over the phases an ellipse's edge takes."""
    ang = math.radians(angle_deg)
    nu, nv = math.cos(ang), math.sin(ang)
    ss = 8
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    vv, uu = np.mgrid[:48, :48].astype(float)
    x = (uu[..., None, None] + sub[None, None, None, :] - 24) * nu + \
        (vv[..., None, None] + sub[None, None, :, None] - 24) * nv
    t = np.linspace(-8, 8, 33)
    pts = np.column_stack((24 - t * nv, 24 + t * nu))  # on the line through (24, 24)
    normals = np.tile([nu, nv], (len(pts), 1))
    errs, errs0 = [], []
    for offset in np.linspace(-0.5, 0.5, 9):
        cov = (x > offset).mean(axis=(2, 3))  # the bright side: beyond the edge along n
        clean = cv2.GaussianBlur(30 + 170 * cov, (0, 0), blur)
        for img, dest in ((clean + rng.normal(0, 2, cov.shape), errs), (clean, errs0)):
            out, keep = refine_edge_points(img.astype(np.float32), pts, normals, 30.0, None)
            assert keep.all()
            d = (out[:, 0] - 24) * nu + (out[:, 1] - 24) * nv
            assert np.std(d) < 0.05
            dest.append(np.median(d) - offset)
    errs, errs0 = np.array(errs), np.array(errs0)
    # noise-free: the interpolation's own phase error (0.048 px at most, blur 0.7 on axis)
    assert np.max(np.abs(errs0)) < 0.05
    assert abs(np.mean(errs0)) < 0.006  # 0.0049 px at blur 1.2
    # with σ = 2 grey: plus 4 × the median's noise (sd ≤ 0.013 px over 20 seeds, any case)
    assert np.max(np.abs(errs)) < 0.05 + 4 * 0.013
    assert abs(np.mean(errs)) < 0.006 + 4 * 0.013 / 3  # the mean of 9 phases


def test_ellipse_normals_and_residuals_against_brute_force(rng):
    e = Ellipse(10.0, -5.0, 30.0, 12.0, 2.3)
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    c, s = math.cos(e.theta), math.sin(e.theta)
    curve = np.column_stack((e.cx + e.a * np.cos(t) * c - e.b * np.sin(t) * s,
                             e.cy + e.a * np.cos(t) * s + e.b * np.sin(t) * c))
    k = rng.integers(0, len(t), 50)
    nrm = ellipse_normals(e, curve[k])
    tangent = np.column_stack((-e.a * np.sin(t[k]) * c - e.b * np.cos(t[k]) * s,
                               -e.a * np.sin(t[k]) * s + e.b * np.cos(t[k]) * c))
    assert np.allclose(np.sum(nrm * tangent, axis=1), 0, atol=1e-9)
    assert np.all(np.sum(nrm * (curve[k] - [e.cx, e.cy]), axis=1) > 0)
    d = rng.uniform(-0.8, 0.8, len(k))
    pts = curve[k] + d[:, None] * nrm
    brute = np.min(np.hypot(pts[:, None, 0] - curve[None, :, 0],
                            pts[:, None, 1] - curve[None, :, 1]), axis=1)
    approx = ellipse_residuals(e, pts)
    assert np.allclose(np.abs(approx), brute, atol=0.02 + 0.05 * np.abs(d).max())
    assert np.all(np.sign(approx) == np.sign(d))


def test_config_validation():
    with pytest.raises(ValueError):
        MeasureConfig(threshold="sauvola")
    with pytest.raises(ValueError):
        MeasureConfig(fit_method="ls")
    with pytest.raises(ValueError):
        MeasureConfig(edge_on_ratio=0.5, face_on_ratio=0.4)
    with pytest.raises(TypeError):
        MeasureConfig("otsu")  # keyword-only
