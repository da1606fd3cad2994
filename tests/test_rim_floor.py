"""The rim normals' model-error floor under a pinhole camera (issue 14, barrel case).

A systematic displacement δ of the rim's outline moves the perspective normal by
(δ/a)/sin β in tilt and (δ/a)·sin β/(1 − cos β) in azimuth (``coinvision.camera.pairs.
rim_floor``): near face-on a pixel-level bias of the outline is worth degrees. The tests check
the two formulas against the exact perspective poses of perturbed ellipses (an independent
computation through ``circle_poses``), and that the floor reaches the frames' errors, so that
a near face-on rim frame weighs less than an oblique one (a flat angular floor gave them the
same weight, and their bias moved ψ by 0.004 rad on 56 px coins).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from coinvision.camera.pairs import FLOOR_SE_MAX, PerspectiveConfig, rim_floor
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses
from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import NormalsConfig, frame_normals
from coinvision.normals.perspective import perspective_frame_normals

RHO = 15.3
CAM = PinholeCamera(732.0, 255.5, 191.5)   # the barrel study's camera (coin ≈ 56 px at 400 mm)
CENTRE = np.array([60.0, -25.0, -400.0])   # off the axis, as the coin crosses the field


def _view_normal(centre: np.ndarray, tilt_deg: float, azimuth_deg: float) -> np.ndarray:
    """A unit normal at `tilt_deg` from the line of sight to `centre`, facing the camera."""
    los = -centre / np.linalg.norm(centre)
    e1 = np.cross([0.0, 0.0, 1.0], los)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(los, e1)
    b, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    return math.cos(b) * los + math.sin(b) * (math.cos(a) * e1 + math.sin(a) * e2)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return 2 * math.atan2(float(np.linalg.norm(a - b)), float(np.linalg.norm(a + b)))


def _nearest_pose(e: Ellipse, n: np.ndarray):
    return min(circle_poses(e, CAM, RHO), key=lambda p: _angle(p.normal, n))


@pytest.mark.parametrize("tilt", [15.0, 30.0, 50.0, 75.0])
@pytest.mark.parametrize("azimuth", [20.0, 200.0])
def test_rim_floor_against_perturbed_poses(tilt, azimuth):
    """The floor's tilt and azimuth terms equal the pose change of the exact ellipse with its
    minor axis moved by δ, and turned by δ/(a − b), within 15 % (the local orthographic
    approximation under a 14° off-axis line of sight)."""
    n = _view_normal(CENTRE, tilt, azimuth)
    e = CAM.ellipse_of_circle(CENTRE, n, RHO)
    pose = _nearest_pose(e, n)
    assert _angle(pose.normal, n) < 1e-6
    delta = 0.05   # px: small enough for the linearisation, large against round-off
    f_tilt, f_az = rim_floor(pose, e.a, delta)
    shrunk = Ellipse(e.cx, e.cy, e.a, e.b - delta, e.theta)
    got_tilt = _angle(_nearest_pose(shrunk, n).normal, n)
    turned = Ellipse(e.cx, e.cy, e.a, e.b, e.theta + delta / (e.a - e.b))
    got_az = _angle(_nearest_pose(turned, n).normal, n)
    assert got_tilt == pytest.approx(f_tilt, rel=0.15)
    assert got_az == pytest.approx(f_az, rel=0.15)


def test_rim_floor_limits():
    """No floor for δ = 0; face-on the azimuth term is capped; it falls as the tilt grows."""
    n = _view_normal(CENTRE, 40.0, 0.0)
    e = CAM.ellipse_of_circle(CENTRE, n, RHO)
    pose = _nearest_pose(e, n)
    assert rim_floor(pose, e.a, 0.0) == (0.0, 0.0)
    sight = -CENTRE / np.linalg.norm(CENTRE)
    face_on = type(pose)(normal=sight, centre=CENTRE)
    t0, a0 = rim_floor(face_on, 28.0, 0.25)
    assert t0 == FLOOR_SE_MAX and a0 == FLOOR_SE_MAX
    floors = [rim_floor(_nearest_pose(CAM.ellipse_of_circle(CENTRE, m, RHO), m), 28.0, 0.25)
              for m in (_view_normal(CENTRE, b, 0.0) for b in (10.0, 30.0, 60.0, 85.0))]
    assert all(x[0] > y[0] and x[1] > y[1] for x, y in itertools.pairwise(floors))
    with pytest.raises(ValueError):
        PerspectiveConfig(rim_floor_px=-0.1)


def _rim_measurement(n: np.ndarray) -> FrameMeasurement:
    e = CAM.ellipse_of_circle(CENTRE, n, RHO)
    s = 0.01   # a tight fit: the floor, not the covariance, sets the errors
    cov = np.diag([s * s, s * s, s * s, s * s, (s / e.a) ** 2])
    fit = EllipseFit(ellipse=e, rms=0.1, cov=cov, n_points=150, method="test")
    return FrameMeasurement(frame=0, t=0.0, rim=fit, rim_mid=fit, heads_visible=None,
                            flags=frozenset({"inner_missing"}))


def test_face_on_rim_frames_weigh_less():
    """A rim frame 15° from face-on gets errors ≈ sin 75°/sin 15° (tilt) times an oblique
    one's at 75°; a flat floor made them equal (ratio 1)."""
    meta = TossMeta()
    se = {}
    for tilt in (15.0, 75.0):
        m = _rim_measurement(_view_normal(CENTRE, tilt, 30.0))
        # as the pipeline does under a pinhole camera: the orthographic outline term off
        # (the rim floor carries it; coinvision.estimate.toss._candidates)
        ortho = frame_normals(m, meta, config=NormalsConfig(silhouette_systematic_px=0.0))
        fn = perspective_frame_normals(ortho, m, CAM, meta)
        se[tilt] = (fn.se_tilt, fn.se_azimuth)
        pose = _nearest_pose(m.rim_mid.ellipse, _view_normal(CENTRE, tilt, 30.0))
        want = rim_floor(pose, m.rim_mid.ellipse.a, PerspectiveConfig().rim_floor_px)
        assert fn.se_tilt >= want[0] and fn.se_azimuth >= want[1]
    ratio = se[15.0][0] / se[75.0][0]
    # the flat floor gives 1, the geometric one 3.73: 10 % tells them apart by far; what else
    # enters (the fits' 0.01 px covariance in quadrature, the two views' a under perspective)
    # moves the ratio by < 0.1 % here
    assert ratio == pytest.approx(math.sin(math.radians(75)) / math.sin(math.radians(15)),
                                  rel=0.1)
    assert se[15.0][1] / se[75.0][1] > 5.0   # cot(7.5°)/cot(37.5°) ≈ 5.8


def test_silhouette_frames_are_open_in_tilt():
    """Near edge-on the measure stage fits no mid-plane and the perspective poses take the
    thick silhouette as the circle's image: its b/a exceeds cos β by up to k = h/(2ρ), so
    the tilt's error is at least atan k (the normals were ≈ 2.5° short of edge-on on 56 px
    renders, 6–8 flat-floor σ); the azimuth (the ellipse's θ) keeps the flat floor."""
    meta = TossMeta()
    k = 0.5 * meta.coin_thickness_mm / (0.5 * meta.coin_diameter_mm)
    n = _view_normal(CENTRE, 86.0, 30.0)
    e = CAM.ellipse_of_circle(CENTRE, n, RHO)
    sil = Ellipse(e.cx, e.cy, e.a, e.b + k * e.a, e.theta)   # the thickness added
    cov = np.diag([1e-4, 1e-4, 1e-4, 1e-4, (0.01 / e.a) ** 2])
    fit = EllipseFit(ellipse=sil, rms=0.1, cov=cov, n_points=150, method="test")
    m = FrameMeasurement(frame=0, t=0.0, rim=fit, rim_mid=None, heads_visible=None,
                         flags=frozenset({"inner_missing", "edge_on"}))
    fn = perspective_frame_normals(frame_normals(m, meta), m, CAM, meta)
    assert fn.has_candidates and "perspective" in fn.flags
    assert fn.se_tilt >= math.atan(k)
    assert fn.se_azimuth < math.radians(1.0)
    # the bias that floor covers: the silhouette's pose is degrees off in tilt
    got = min(_angle(c, n) for c in fn.candidates)
    assert math.radians(1.0) < got <= 1.2 * math.atan(k)
