"""Perspective cameras in the pipeline (issue 7): the thick coin's concentric pair, the tilt in
one frame, the perspective candidates, the camera decision and its report.

The geometry is checked against independent constructions: the exact images of the circles
(``PinholeCamera.ellipse_of_circle``, i.e. the projected conic), the renderer's truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.camera.decide import (
    CameraConfig,
    CameraModel,
    calibration_with_camera,
    decide_camera,
)
from coinvision.camera.pairs import midplane_inner, pair_tilt
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses
from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.calibration import CalibrationReport
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import frame_normals
from coinvision.normals.perspective import perspective_frame_normals

RHO, H, K = 15.3, 2.15, 0.5
CAM = PinholeCamera(1300.0, 239.5, 179.5)


def _normal(tilt_deg: float, azimuth_deg: float) -> np.ndarray:
    b, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    return np.array([math.sin(b) * math.cos(a), math.sin(b) * math.sin(a), math.cos(b)])


def _view_normal(centre: np.ndarray, tilt_deg: float, azimuth_deg: float) -> np.ndarray:
    """A unit normal at `tilt_deg` from the line of sight to `centre`, facing the camera."""
    los = -centre / np.linalg.norm(centre)
    helper = np.array([0.0, 0.0, 1.0]) if abs(los[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(helper, los)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(los, e1)
    b, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    return math.cos(b) * los + math.sin(b) * (math.cos(a) * e1 + math.sin(a) * e2)


def _fit(e: Ellipse, sigma: float = 0.02) -> EllipseFit:
    cov = np.diag([sigma ** 2, sigma ** 2, sigma ** 2, sigma ** 2, (sigma / e.a) ** 2])
    return EllipseFit(ellipse=e, rms=0.1, cov=cov, n_points=200, method="test")


def _measurement(frame: int, centre: np.ndarray, n: np.ndarray, cam: PinholeCamera,
                 *, inner: bool = True) -> FrameMeasurement:
    """Exact images of the thick coin's mid-plane rim and the disk on the face seen."""
    rim = cam.ellipse_of_circle(centre, n, RHO)
    disk = cam.ellipse_of_circle(centre + 0.5 * H * n, n, K * RHO) if inner else None
    return FrameMeasurement(frame=frame, t=frame / 600.0, rim=_fit(rim), rim_mid=_fit(rim),
                            inner=_fit(disk) if disk is not None else None,
                            heads_visible=True if inner else None,
                            flags=frozenset() if inner else frozenset({"inner_missing"}))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(2 * math.atan2(np.linalg.norm(a - b), np.linalg.norm(a + b)))


# ------------------------------------------------------------------ the disk to the mid-plane
@pytest.mark.parametrize("tilt", [0.0, 20.0, 45.0, 70.0, 85.0])
@pytest.mark.parametrize("azimuth", [0.0, 100.0, 230.0])
@pytest.mark.parametrize("offset", [(0.0, 0.0), (60.0, -40.0)])
def test_midplane_inner_is_the_image_of_the_midplane_disk(tilt, azimuth, offset):
    """Carrying the face disk's exact image by the pose's homography gives the exact image of
    the same disk in the mid-plane (independently projected)."""
    centre = np.array([offset[0], offset[1], -400.0])
    n = _view_normal(centre, tilt, azimuth)
    face = CAM.ellipse_of_circle(centre + 0.5 * H * n, n, K * RHO)
    want = CAM.ellipse_of_circle(centre, n, K * RHO)
    pose = min(circle_poses(CAM.ellipse_of_circle(centre, n, RHO), CAM, RHO),
               key=lambda p: _angle_deg(p.normal, n))
    got = midplane_inner(face, pose, CAM, thickness_mm=H)
    assert np.allclose(got.params[:4], want.params[:4], atol=1e-6)
    if tilt >= 20.0:
        assert abs(got.theta - want.theta) < 1e-6


def test_midplane_inner_orthographic_limit():
    """camera=None translates by −(h/2)·s·(n_X, −n_Y): the pinhole result as f, D → ∞ at
    fixed s = f/D."""
    s = 3.0
    n = _normal(50.0, 30.0)
    far = PinholeCamera(3.0e6, 0.0, 0.0)
    centre = np.array([0.0, 0.0, -1.0e6])
    face = far.ellipse_of_circle(centre + 0.5 * H * n, n, K * RHO)
    pose = min(circle_poses(far.ellipse_of_circle(centre, n, RHO), far, RHO),
               key=lambda p: _angle_deg(p.normal, n))
    pin = midplane_inner(face, pose, far, thickness_mm=H)
    ortho = midplane_inner(face, (n, s), None, thickness_mm=H)
    assert abs(ortho.cx - face.cx) > 1.0  # the shift is real
    assert np.allclose(ortho.params[:4], pin.params[:4], atol=1e-3)


# ------------------------------------------------------------------------- tilt in one frame
@pytest.mark.parametrize("tilt", [10.0, 30.0, 50.0, 70.0, 80.0])
@pytest.mark.parametrize("azimuth", [0.0, 60.0, 135.0, 200.0, 300.0])
def test_pair_tilt_picks_the_true_pose(tilt, azimuth):
    centre = np.array([-70.0, 30.0, -380.0])
    n = _view_normal(centre, tilt, azimuth)
    m = _measurement(0, centre, n, CAM)
    pt = pair_tilt(m.rim_mid, m.inner, CAM, radius_mm=RHO, thickness_mm=H, ratio=K)
    assert pt.confident, pt.z
    assert _angle_deg(pt.poses[pt.index].normal, n) < 1e-4
    assert pt.distances_px[pt.index] < 1e-4
    assert _angle_deg(pt.poses[1 - pt.index].normal, n) > 1.0


def test_pair_tilt_face_on_is_not_confident():
    centre = np.array([0.0, 0.0, -400.0])
    n = _view_normal(centre, 0.5, 10.0)
    m = _measurement(0, centre, n, CAM)
    pt = pair_tilt(m.rim_mid, m.inner, CAM, radius_mm=RHO, thickness_mm=H, ratio=K)
    assert not pt.confident


# ------------------------------------------------------------------- perspective candidates
@pytest.mark.parametrize("tilt", [15.0, 45.0, 75.0])
@pytest.mark.parametrize("azimuth", [0.0, 120.0, 250.0])
def test_perspective_candidates_layout_and_tilt(tilt, azimuth):
    """Rows (p₊, p₋, −p₋, −p₊); the true normal is the only allowed row with the disk seen;
    without the disk the true normal is among the allowed rows and the tilt is open."""
    meta = TossMeta()
    centre = np.array([90.0, -50.0, -350.0])
    n = _view_normal(centre, tilt, azimuth)
    m = _measurement(3, centre, n, CAM)
    fn = perspective_frame_normals(frame_normals(m, meta), m, CAM, meta)
    c = fn.candidates
    assert np.allclose(c[2], -c[1]) and np.allclose(c[3], -c[0])
    assert "perspective" in fn.flags and "pair_tilt" in fn.flags
    assert np.count_nonzero(fn.allowed) == 1
    assert _angle_deg(c[int(np.argmax(fn.allowed))], n) < 1e-3
    # the orthographic candidates are off by about the line of sight's angle to the axis
    e = m.inner.ellipse
    ortho = normal_candidates_array(e.b / e.a, e.theta)[0]
    assert min(_angle_deg(o, n) for o in ortho) > 5.0
    m2 = _measurement(3, centre, n, CAM, inner=False)
    fn2 = perspective_frame_normals(frame_normals(m2, meta), m2, CAM, meta)
    assert "pair_tilt" not in fn2.flags
    best = min(range(4), key=lambda i: _angle_deg(fn2.candidates[i], n))
    assert _angle_deg(fn2.candidates[best], n) < 1e-3
    assert fn2.allowed_no_face is not None and fn2.allowed_no_face.all()


# -------------------------------------------------------------------- focal length, decision
def _toss(cam: PinholeCamera, n_frames: int = 40, seed: int = 0) -> list[FrameMeasurement]:
    """A coin crossing the field, turning; exact ellipses (disk seen when facing heads)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_frames):
        x = -120.0 + 240.0 * k / (n_frames - 1)
        centre = np.array([x * 380.0 / cam.f_px, 20.0 * math.sin(k / 7), -380.0])
        n = _view_normal(centre, float(rng.uniform(15, 75)), float(rng.uniform(0, 360)))
        out.append(_measurement(k, centre, n, cam))
    return out


def test_focal_length_from_exact_thick_pairs():
    """f from the rim and the disk carried to the mid-plane: within 0.5 % on exact images."""
    ms = _toss(CAM)
    cm = decide_camera(ms, TossMeta(), image_size=(480, 360))
    assert cm.model == "pinhole" and cm.source == "estimated"
    assert abs(cm.f_px / CAM.f_px - 1) < 0.005, cm.f_px
    assert cm.bias_deg_max > 1.0
    assert "perspective: f = " in cm.text


def test_decide_camera_sources_and_orthographic():
    ms = _toss(CAM, n_frames=12)
    given = decide_camera(ms, TossMeta(focal_length_px=1300.0), image_size=(480, 360))
    assert (given.model, given.source, given.f_px) == ("pinhole", "toss.json", 1300.0)
    opt = decide_camera(ms, TossMeta(focal_length_px=1300.0), image_size=(480, 360),
                        config=CameraConfig(focal_px=1250.0))
    assert (opt.source, opt.f_px) == ("option", 1250.0)
    forced = decide_camera(ms, TossMeta(focal_length_px=1300.0), image_size=(480, 360),
                           config=CameraConfig(mode="orthographic"))
    assert forced.model == "orthographic" and forced.pinhole is None
    # a given f so large that the models agree: orthographic
    huge = decide_camera(ms, TossMeta(focal_length_px=1.0e7), image_size=(480, 360))
    assert huge.model == "orthographic" and huge.bias_deg_max < 0.25


def test_decide_camera_on_orthographic_images():
    """Exact orthographic images (the pinhole at f = 1e8 px, D scaled): "orthographic"."""
    far = PinholeCamera(1.0e8, 239.5, 179.5)
    rng = np.random.default_rng(5)
    ms = []
    for k in range(30):
        centre = np.array([(-60.0 + 4 * k) / far.f_px * 3.2e7, 0.0, -3.2e7])
        n = _view_normal(centre, float(rng.uniform(15, 75)), float(rng.uniform(0, 360)))
        ms.append(_measurement(k, centre, n, far))
    cm = decide_camera(ms, TossMeta(), image_size=(480, 360))
    assert cm.model == "orthographic", cm.text


def test_calibration_with_camera_answers_perspective_warning():
    rep = CalibrationReport(False, "perspective?", "perspective? check failed: perspective?: x",
                            {"n_frames": 10}, ["perspective?: x", "moving depth?: y"])
    cam = CameraModel("pinhole", 1500.0, 20.0, 0.0, 0.0, "estimated", bias_deg_max=5.0,
                      text="perspective: f = 1500 ± 20 px")
    out = calibration_with_camera(rep, cam)
    assert out.model == "perspective"
    assert out.warnings == ["moving depth?: y"]
    assert out.figures["camera_f_px"] == 1500.0 and out.figures["n_frames"] == 10
    assert "perspective: f = 1500" in out.verdict and "perspective?: x" not in out.verdict
    d = cam.to_dict()
    assert (d["model"], d["f_px"], d["se_f_px"], d["source"]) == ("pinhole", 1500.0, 20.0,
                                                                  "estimated")
    ortho = calibration_with_camera(rep, CameraModel("orthographic", math.inf, math.inf, 0, 0,
                                                     "default"))
    assert ortho.model == "perspective?" and len(ortho.warnings) == 2
    assert ortho.figures["camera_model"] == "orthographic"


# ------------------------------------------------------------------ the pipeline on renders
def _study():
    import importlib

    return importlib.import_module("pipelines.studies.perspective")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Render study tosses on demand (cached per module): name -> (dir, truth)."""
    import json

    study = _study()
    root = tmp_path_factory.mktemp("perspective")
    cache: dict[str, tuple] = {}

    def get(kind: str, seed: int, n_frames: int | None = None):
        key = f"{kind}{seed}-{n_frames}"
        if key not in cache:
            toss, cam, rp = (study.perspective_toss(seed) if kind == "persp"
                             else study.orthographic_toss(seed))
            if n_frames is not None:
                from dataclasses import replace

                vx = toss.velocity_mm_s[0] * toss.n_frames / n_frames
                toss = replace(toss, n_frames=n_frames, velocity_mm_s=(vx, 0.0, 0.0))
            d = root / key
            study._render(d, (toss, cam, rp), seed)
            cache[key] = (d, json.loads((d / "truth.json").read_text()))
        return cache[key]

    return get


def _errors(analysis, truth):
    psi = truth["motion"]["psi"]
    tn = {int(f["frame"]): np.asarray(f["normal"]) for f in truth["frames"]}
    est = analysis.estimate
    ang = [_angle_deg(est.normals[i], tn[int(f)]) for i, f in enumerate(est.frames)
           if est.used[i]]
    return abs(est.psi_folded - min(psi, math.pi - psi)), float(np.median(ang))


def test_pipeline_on_a_perspective_render(rendered):
    """f estimated within 5 %, ψ and the normals within the acceptance bounds; the
    orthographic pipeline's normals are degrees off on the same frames; summary fields."""
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss, summary_dict
    from coinvision.pipeline_config import load_pipeline

    d, truth = rendered("persp", 1, 70)
    a = analyse_toss(open_toss(d), load_pipeline("default"))
    f_true = truth["camera"]["focal_px"]
    assert a.camera.model == "pinhole" and a.camera.source == "estimated"
    assert abs(a.camera.f_px / f_true - 1) < 0.05, (a.camera.f_px, f_true)
    dpsi, med = _errors(a, truth)
    assert dpsi < 0.02 and med < 0.7, (dpsi, med)
    s = summary_dict(a)
    assert s["calibration"]["model"] == "perspective"
    assert s["camera"]["model"] == "pinhole" and s["camera"]["source"] == "estimated"
    assert s["camera"]["f_px"] == pytest.approx(a.camera.f_px)
    assert "perspective: f = " in s["calibration"]["verdict"]
    o = analyse_toss(open_toss(d), load_pipeline("default"),
                     camera_config=CameraConfig(mode="orthographic"))
    assert o.camera.model == "orthographic" and summary_dict(o)["camera"]["f_px"] is None
    _, med_o = _errors(o, truth)
    assert med_o > 1.0 > med
    # a focal length given as an option is used as is
    g = analyse_toss(open_toss(d), load_pipeline("default"), focal_px=f_true)
    assert (g.camera.source, g.camera.f_px) == ("option", f_true)
    assert _errors(g, truth)[1] < 0.7


def test_pipeline_on_an_orthographic_render_is_unchanged(rendered):
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss
    from coinvision.pipeline_config import load_pipeline

    d, _ = rendered("ortho", 0, 60)
    a = analyse_toss(open_toss(d), load_pipeline("default"))
    o = analyse_toss(open_toss(d), load_pipeline("default"),
                     camera_config=CameraConfig(mode="orthographic"))
    assert a.camera.model == "orthographic", a.camera.text
    assert a.calibration.model != "perspective"
    assert a.estimate.psi == o.estimate.psi
    assert np.array_equal(a.estimate.normals, o.estimate.normals, equal_nan=True)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 4, 8, 11])
def test_pipeline_perspective_sweep(rendered, seed):
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss
    from coinvision.pipeline_config import load_pipeline

    d, truth = rendered("persp", seed)
    a = analyse_toss(open_toss(d), load_pipeline("default"))
    assert abs(a.camera.f_px / truth["camera"]["focal_px"] - 1) < 0.05
    dpsi, med = _errors(a, truth)
    assert dpsi < 0.02 and med < 0.7, (dpsi, med)


def test_report_cli_focal_px(rendered, tmp_path, capsys):
    import json

    from coinvision.cli import main

    d, _ = rendered("ortho", 0, 60)
    rc = main(["report", str(d), "--focal-px", "1400", "--no-plots", "--json",
               "--out", str(tmp_path / "out")])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["camera"]["source"], s["camera"]["f_px"]) == ("option", 1400.0)
    assert main(["report", str(d), "--focal-px", "-3", "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "--focal-px" in err and len(err.strip().splitlines()) == 1
