"""The lens model (coinvision.camera.lens), toss.json's intrinsics, and the renderer's lens,
each against OpenCV's own projection (an independent implementation of the same model)."""

import json
import math

import cv2
import numpy as np
import pytest

from coinvision.camera.lens import Intrinsics, RollingShutter, intrinsics_from_meta
from coinvision.errors import InputError
from coinvision.ingest.metadata import TossMeta, read_calibration
from coinvision.synth.camera import CameraParams

K = np.array([[732.0, 0.0, 270.0], [0.0, 735.0, 180.0], [0.0, 0.0, 1.0]])
D = (-0.08, 0.01, 0.001, -0.002, 0.003)


def _cv_project(points_cv: np.ndarray, k: np.ndarray, d) -> np.ndarray:
    uv, _ = cv2.projectPoints(points_cv.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k,
                              np.asarray(d, float))
    return uv.reshape(-1, 2)


def _scene(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack((rng.uniform(-150, 150, n), rng.uniform(-110, 110, n),
                            rng.uniform(350, 450, n)))   # x right, y down, z forward (mm)


def test_distort_matches_opencv_projection():
    lens = Intrinsics.from_matrix(K, D)
    p = _scene()
    ideal = np.column_stack((lens.fx * p[:, 0] / p[:, 2] + lens.cx,
                             lens.fx * p[:, 1] / p[:, 2] + lens.cy))
    # 1e-9 px: both are the same closed form in double precision
    assert np.allclose(lens.distort(ideal), _cv_project(p, K, D), atol=1e-9)


def test_undistort_inverts_distort():
    lens = Intrinsics.from_matrix(K, D)
    p = _scene(seed=1)
    ideal = np.column_stack((lens.fx * p[:, 0] / p[:, 2] + lens.cx,
                             lens.fx * p[:, 1] / p[:, 2] + lens.cy))
    # OpenCV's iteration is stopped at 1e-12 (normalised): ~1e-9 px; allow 1e-6 px
    assert np.allclose(lens.undistort(lens.distort(ideal)), ideal, atol=1e-6)


def test_no_distortion_square_pixels_is_identity():
    lens = Intrinsics(700.0, 700.0, 100.0, 80.0)
    assert not lens.distorts
    uv = np.array([[3.0, 4.0], [300.0, 200.0]])
    assert np.array_equal(lens.undistort(uv), uv)
    # non-square pixels: v is rescaled to square pixels of fx
    sq = Intrinsics(700.0, 770.0, 100.0, 80.0)
    assert sq.distorts
    assert np.allclose(sq.undistort(np.array([[100.0, 80.0 + 77.0]])), [[100.0, 150.0]])


def test_rolling_shutter_row_time():
    rs = RollingShutter(0.004, 481)
    assert np.allclose(rs.row_time(np.array([0.0, 240.0, 480.0])), [0.0, 0.002, 0.004])
    assert np.all(RollingShutter(0.0, 481).row_time(np.array([7.0])) == 0)
    with pytest.raises(ValueError):
        RollingShutter(-1.0, 10)


def test_toss_json_intrinsics(tmp_path):
    meta = TossMeta.from_dict({"camera_matrix": K.tolist(), "dist_coeffs": list(D)})
    intr = intrinsics_from_meta(meta, (512, 384))
    assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.dist) == (732.0, 735.0, 270.0, 180.0, D)
    f_only = intrinsics_from_meta(TossMeta(focal_length_px=900.0), (512, 384))
    assert (f_only.fx, f_only.fy, f_only.cx, f_only.cy) == (900.0, 900.0, 255.5, 191.5)
    assert intrinsics_from_meta(TossMeta(), (512, 384)) is None
    for bad, word in (({"camera_matrix": [[1, 0], [0, 1]]}, "3×3"),
                      ({"camera_matrix": [[700, 0, 1], [0, 700, 1], [0, 1, 1]]}, "[0, 0, 1]"),
                      ({"dist_coeffs": [0.1, 0.2, 0.3]}, "4, 5 or 8"),
                      ({"dist_coeffs": [0.1, 0, 0, 0]}, "needs camera_matrix"),
                      ({"rolling_shutter_readout_s": -1}, ">= 0"),
                      ({"calibration": 3}, "file path")):
        with pytest.raises(InputError, match=r"x\.json") as exc:
            TossMeta.from_dict(bad, source="x.json")
        assert word in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("suffix", [".yml", ".json"])
def test_calibration_file_beside_toss_json(tmp_path, suffix):
    cal = tmp_path / f"cam{suffix}"
    fs = cv2.FileStorage(str(cal), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.asarray(D).reshape(1, 5))
    fs.release()
    (tmp_path / "toss.json").write_text(json.dumps({"calibration": cal.name}))
    meta = TossMeta.read(tmp_path / "toss.json")
    assert np.allclose(meta.camera_matrix, K) and np.allclose(meta.dist_coeffs, D)
    assert read_calibration(cal)[1] == pytest.approx(D)
    (tmp_path / "toss.json").write_text(json.dumps({"calibration": "missing.yml"}))
    with pytest.raises(InputError, match=r"missing\.yml: calibration file not found"):
        TossMeta.read(tmp_path / "toss.json")
    bad = tmp_path / "bad.yml"
    bad.write_text("%YAML:1.0\nfoo: 1\n")
    with pytest.raises(InputError, match=r"bad\.yml: no camera_matrix"):
        read_calibration(bad)


def test_renderer_lens_matches_opencv():
    cam = CameraParams(width=512, height=384, projection="perspective", focal_px=732.0,
                       distance_mm=400.0, principal_point=(280.0, 170.0), dist_coeffs=D)
    p_cv = _scene(seed=2)
    x = p_cv * np.array([1.0, -1.0, -1.0])          # camera frame: Y up, Z toward the viewer
    k = np.array(cam.camera_matrix)
    uv = cam.project(x)
    assert np.allclose(uv, _cv_project(p_cv, k, D), atol=1e-9)
    _, d = cam.rays(uv[:, 0], uv[:, 1], x[0])
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    xn = x / np.linalg.norm(x, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(d - xn, axis=1)) < 1e-9   # rad; undistortion to 1e-12


def test_renderer_orthographic_lens():
    cam = CameraParams(width=320, height=240, dist_coeffs=(-0.1, 0, 0, 0, 0))
    x = np.array([[20.0, 15.0, 0.0]]) + cam.target
    u, v = cam.project(x)[0]
    f, (u0, v0), s = cam.focal, cam.centre_px, cam.scale_px_per_mm
    xn, yn = s * 20.0 / f, -s * 15.0 / f
    r2 = xn * xn + yn * yn
    assert (u, v) == pytest.approx((u0 + f * xn * (1 - 0.1 * r2), v0 + f * yn * (1 - 0.1 * r2)))
    assert math.isclose(float(cam.project_ideal(x)[0, 0]), u0 + s * 20.0)
