"""The two-circle calibration check, on ellipses built by projecting 3-D circles.

Independent construction: points on the coin's circles (mid-plane rim, the painted disk h/2
above it) are projected by an orthographic or pinhole camera, optionally with non-square
pixels or a changing depth; the rim is the convex hull of the coin's two face circles (the
thick coin's silhouette) and each outline is fitted by OpenCV's direct fit, normalised here.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.measure.calibration import check_calibration, frame_calibration
from coinvision.measure.types import FrameMeasurement

RHO = 15.3  # mm
H = 2.15  # mm
K = 0.5


def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, t)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _circle(centre: np.ndarray, n: np.ndarray, r: float, m: int = 1440) -> np.ndarray:
    e1, e2 = _basis(n)
    phi = np.linspace(0, 2 * np.pi, m, endpoint=False)
    return centre + r * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def _project(p: np.ndarray, *, s: float, focal: float | None, aspect: float = 1.0,
             u0: float = 320.0, v0: float = 240.0) -> np.ndarray:
    """Camera frame X right, Y up, Z toward the viewer (docs/conventions.md §1); a pinhole at Z =
    D."""
    if focal is None:
        x, y = s * p[:, 0], s * p[:, 1]
    else:
        depth = focal / s - p[:, 2]  # camera at Z = focal/s mm: scale s at Z = 0
        x, y = focal * p[:, 0] / depth, focal * p[:, 1] / depth
    return np.column_stack((u0 + aspect * x, v0 - y))


def _fit(points: np.ndarray) -> Ellipse:
    (cx, cy), (w, h), ang = cv2.fitEllipseDirect(points.astype(np.float32))
    a, b, th = w / 2, h / 2, math.radians(ang)
    if b > a:
        a, b, th = b, a, th + math.pi / 2
    return Ellipse(float(cx), float(cy), float(a), float(b), float(th % math.pi))


def _silhouette(top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    hull = cv2.convexHull(np.vstack((top, bottom)).astype(np.float32))[:, 0, :].astype(float)
    seg = np.roll(hull, -1, axis=0) - hull
    length = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate(([0.0], np.cumsum(length)))
    s = np.linspace(0, cum[-1], 1200, endpoint=False)
    i = np.searchsorted(cum, s, side="right") - 1
    f = (s - cum[i]) / length[i]
    return hull[i] + f[:, None] * seg[i]


def _wrap(e: Ellipse) -> EllipseFit:
    return EllipseFit(e, 0.01, np.eye(5) * 1e-6, 100, "test")


def toss(rng: np.random.Generator, *, n: int = 40, s: float = 3.0, focal: float | None = None,
         aspect: float = 1.0, thickness: float = H, paint: float = K, depth_drift: float = 0.0,
         fps: float = 600.0, midplane: bool = True) -> list[FrameMeasurement]:
    """Frames of a coin with random heads-up normals (b/a ≥ 0.2) moving about the centre;
    ``midplane``: with the mid-plane ellipse measured (``rim_mid``), as the measure stage does
    for a thick coin."""
    out = []
    for k in range(n):
        nz = rng.uniform(0.2, 0.98)
        az = rng.uniform(0, 2 * np.pi)
        normal = np.array([math.sqrt(1 - nz * nz) * math.cos(az),
                           math.sqrt(1 - nz * nz) * math.sin(az), nz])
        centre = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), 0.0])
        sk = s * (1.0 + depth_drift * k / (n - 1))
        proj = dict(s=sk, focal=focal, aspect=aspect)
        top = _project(_circle(centre + 0.5 * thickness * normal, normal, RHO), **proj)
        bottom = _project(_circle(centre - 0.5 * thickness * normal, normal, RHO), **proj)
        rim = _fit(_silhouette(top, bottom)) if thickness > 0 else _fit(top)
        mid = _fit(_project(_circle(centre, normal, RHO), **proj)) if midplane else None
        inner = _fit(_project(_circle(centre + 0.5 * thickness * normal, normal, paint * RHO),
                              **proj))
        out.append(FrameMeasurement(k, k / fps, rim=_wrap(rim), inner=_wrap(inner),
                                    heads_visible=True, rim_mid=mid and _wrap(mid)))
    return out


def test_orthographic_thick_coin_passes(rng):
    rep = check_calibration(toss(rng), inner_disk_ratio=K, coin_thickness_ratio=H / RHO)
    assert rep.ok, rep.warnings
    assert rep.model == "orthographic"
    assert rep.verdict.startswith("orthographic OK: centre offset median")
    f = rep.figures
    assert f["n_frames"] == 40
    assert abs(f["radius_ratio_mean"] - K) < 1e-3
    assert abs(f["rim_major_mean_px"] - 3.0 * RHO) < 0.05
    assert abs(f["centre_offset_excess_median_px"]) < 0.02
    # the thickness offset is real: the raw centre offset is large
    assert f["centre_offset_median_px"] > 1.0


def test_thickness_must_be_modelled(rng):
    """The same orthographic thick-coin toss, analysed as a thin disk, looks like perspective."""
    rep = check_calibration(toss(rng), inner_disk_ratio=K, coin_thickness_ratio=0.0)
    assert not rep.ok
    assert rep.model == "perspective?"


def test_thick_silhouette_alone_is_not_constant(rng):
    """Without the mid-plane ellipse, the silhouette fit's a grows with tilt (by 1–8 %)."""
    rep = check_calibration(toss(rng, midplane=False), coin_thickness_ratio=H / RHO)
    assert not rep.ok
    assert any("not constant" in w for w in rep.warnings)


def test_thin_disk_orthographic_passes(rng):
    rep = check_calibration(toss(rng, thickness=0.0), coin_thickness_ratio=0.0)
    assert rep.ok, rep.warnings
    assert rep.figures["centre_offset_median_px"] < 1e-3


@pytest.mark.parametrize("distance_mm", [200.0, 400.0])
def test_close_perspective_flagged_and_focal_estimated(rng, distance_mm):
    s = 3.0
    focal = s * distance_mm
    rep = check_calibration(toss(rng, focal=focal, s=s), coin_thickness_ratio=H / RHO)
    assert not rep.ok
    assert rep.model == "perspective?"
    assert any(w.startswith("perspective?") for w in rep.warnings)
    assert rep.figures["focal_length_px"] == pytest.approx(focal, rel=0.25)


def test_far_perspective_passes(rng):
    rep = check_calibration(toss(rng, focal=3.0 * 20000.0), coin_thickness_ratio=H / RHO)
    assert rep.ok, rep.warnings


@pytest.mark.parametrize("aspect", [1.05, 0.96])
def test_non_square_pixels_flagged(rng, aspect):
    rep = check_calibration(toss(rng, aspect=aspect), coin_thickness_ratio=H / RHO)
    assert not rep.ok
    assert rep.model == "non-square pixels?"
    assert rep.figures["pixel_aspect"] == pytest.approx(max(aspect, 1 / aspect), abs=0.01)
    # the longest direction: u (θ = 0) if pixels are wide, v (θ = 90°) if narrow
    expect = 0.0 if aspect > 1 else math.pi / 2
    d = (rep.figures["aspect_angle"] - expect + math.pi / 2) % math.pi - math.pi / 2
    assert abs(d) < math.radians(5)


def test_moving_depth_flagged(rng):
    rep = check_calibration(toss(rng, depth_drift=0.05), coin_thickness_ratio=H / RHO)
    assert not rep.ok
    assert rep.model == "moving depth?"
    assert rep.figures["depth_drift"] == pytest.approx(0.05, abs=0.005)


def test_wrong_paint_ratio_flagged(rng):
    rep = check_calibration(toss(rng, paint=0.55), inner_disk_ratio=0.5,
                            coin_thickness_ratio=H / RHO)
    assert not rep.ok
    assert any("paint ratio" in w for w in rep.warnings)
    assert rep.figures["radius_ratio_mean"] == pytest.approx(0.55, abs=1e-3)


def test_too_few_frames_unchecked(rng):
    rep = check_calibration(toss(rng, n=4), coin_thickness_ratio=H / RHO)
    assert not rep.ok and rep.model == "unchecked"
    assert rep.to_dict()["model"] == "unchecked"


@pytest.mark.parametrize("nz", [0.2, 0.5, 0.8, 0.99])
@pytest.mark.parametrize("az_deg", [0.0, 37.0, 90.0, 143.0, 180.0, 271.0])
def test_frame_calibration_thickness_offset(nz, az_deg):
    """Orthographically the disk's centre is (h/2)·s·sin β from the rim's, along the minor
    axis, and the silhouette's b/a exceeds cos β by (h/2ρ)·sin β."""
    az = math.radians(az_deg)
    normal = np.array([math.sqrt(1 - nz * nz) * math.cos(az),
                       math.sqrt(1 - nz * nz) * math.sin(az), nz])
    c0 = np.zeros(3)
    s = 3.0
    top = _project(_circle(c0 + 0.5 * H * normal, normal, RHO), s=s, focal=None)
    bottom = _project(_circle(c0 - 0.5 * H * normal, normal, RHO), s=s, focal=None)
    rim = _fit(_silhouette(top, bottom))
    mid = _fit(_project(_circle(c0, normal, RHO), s=s, focal=None))
    inner = _fit(_project(_circle(c0 + 0.5 * H * normal, normal, K * RHO), s=s, focal=None))
    sin_beta = math.sqrt(1 - nz * nz)
    cal = frame_calibration(mid, inner, coin_thickness_ratio=H / RHO, midplane=True)
    assert abs(cal.offset_minor_px) == pytest.approx(0.5 * H * s * sin_beta, abs=1e-3)
    assert abs(cal.offset_major_px) < 1e-3
    assert cal.offset_excess_px == pytest.approx(0.0, abs=1e-3)
    assert cal.major_ratio == pytest.approx(K, abs=1e-4)
    assert cal.ratio_diff == pytest.approx(0.0, abs=1e-4)
    assert cal.ratio_diff_expected == 0.0
    # against the silhouette: the same centre offset; b/a widened by ≈ (h/2ρ)·sin β
    sil = frame_calibration(rim, inner, coin_thickness_ratio=H / RHO)
    assert sil.offset_minor_px == pytest.approx(cal.offset_minor_px, abs=2e-3)
    assert sil.ratio_diff_expected == pytest.approx(0.5 * H / RHO * sin_beta, rel=1e-4)
    assert sil.ratio_diff == pytest.approx(sil.ratio_diff_expected, abs=0.015)
    # the offset points along the image of the heads normal (X → +u, Y → −v)
    m_img = np.array([normal[0], -normal[1]])
    if np.linalg.norm(m_img) > 0.1:
        off = np.array([inner.cx - rim.cx, inner.cy - rim.cy])
        assert off @ m_img > 0


@pytest.mark.parametrize(("rim_deg", "inner_deg", "expect_deg"),
                         [(179.0, 1.0, 2.0), (1.0, 179.0, -2.0), (0.0, 0.0, 0.0),
                          (90.0, 100.0, 10.0), (10.0, 170.0, -20.0)])
def test_theta_difference_wraps(rim_deg, inner_deg, expect_deg):
    rim = Ellipse(0.0, 0.0, 40.0, 20.0, math.radians(rim_deg))
    inner = Ellipse(0.0, 0.0, 20.0, 10.0, math.radians(inner_deg))
    cal = frame_calibration(rim, inner, coin_thickness_ratio=0.0)
    assert math.degrees(cal.theta_diff) == pytest.approx(expect_deg, abs=1e-9)
