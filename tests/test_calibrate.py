"""``coinvision calibrate`` end to end on chessboards rendered through a distorting lens."""

import json

import cv2
import numpy as np
import pytest

from coinvision.cli import main
from coinvision.ingest.metadata import TossMeta
from coinvision.synth.camera import CameraParams
from coinvision.synth.chessboard import board_poses, object_points, render_board, write_boards

CAM = CameraParams(width=384, height=288, projection="perspective", focal_px=560.0,
                   distance_mm=400.0, principal_point=(200.0, 135.0),
                   dist_coeffs=(-0.08, 0.0, 0.0, 0.0, 0.0))


def test_board_corners_are_where_opencv_projects_them():
    pose = board_poses(CAM, 1, cols=7, rows=5, square_mm=15.0, seed=4)[0]
    img, corners = render_board(CAM, pose, cols=7, rows=5, square_mm=15.0, supersample=4)
    flip = np.diag([1.0, -1.0, -1.0])
    r = pose.rotation @ flip                      # board → camera frame (Y up, Z to viewer)
    mid = np.array([3 * 15.0, 2 * 15.0, 0.0])
    r_cv = flip @ r                               # board → OpenCV frame (y down, z forward)
    t_cv = flip @ (pose.centre_mm - r @ mid)
    uv, _ = cv2.projectPoints(object_points(7, 5, 15.0), cv2.Rodrigues(r_cv)[0], t_cv,
                              np.array(CAM.camera_matrix), np.array(CAM.dist_coeffs))
    assert np.allclose(corners, uv.reshape(-1, 2), atol=1e-6)
    found, c = cv2.findChessboardCorners(img, (7, 5))
    assert found
    c = cv2.cornerSubPix(img, c, (5, 5), (-1, -1),
                         (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
    err = np.linalg.norm(c.reshape(-1, 2) - corners, axis=1)
    err_rev = np.linalg.norm(c.reshape(-1, 2)[::-1] - corners, axis=1)
    assert min(np.median(err), np.median(err_rev)) < 0.1   # px: sub-pixel corners


def test_calibrate_end_to_end(tmp_path, capsys):
    boards = tmp_path / "boards"
    boards.mkdir()
    write_boards(boards, CAM, 12, board="8x6", noise_sigma=1.0, seed=2)
    square = json.loads((boards / "boards.json").read_text())["square_mm"]
    out = tmp_path / "cal.yml"
    assert main(["calibrate", str(boards), "--board", "8x6", "--square-mm", str(square),
                 "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    k = np.array(res["camera_matrix"])
    d = res["distortion_coefficients"]
    # the acceptance: f within 0.5 %, k1 within 0.005, principal point within 2 px
    assert abs(k[0, 0] / 560.0 - 1) < 0.005 and abs(k[1, 1] / 560.0 - 1) < 0.005
    assert abs(d[0] + 0.08) < 0.005
    assert np.hypot(k[0, 2] - 200.0, k[1, 2] - 135.0) < 2.0
    assert 0 < res["rms_reprojection_error_px"] < 0.3
    # the file is what toss.json's calibration field reads
    (tmp_path / "toss.json").write_text(json.dumps({"calibration": "cal.yml"}))
    meta = TossMeta.read(tmp_path / "toss.json")
    assert np.allclose(meta.camera_matrix, k) and np.allclose(meta.dist_coeffs, d)


@pytest.mark.parametrize("argv, code, text", [
    (["--board", "9"], 2, "COLSxROWS"),
    (["--board", "9x6", "--square-mm", "0"], 2, "--square-mm"),
    (["--board", "9x6", "--out", "x.txt"], 2, ".yml, .yaml or .json"),
])
def test_calibrate_bad_options(tmp_path, capsys, argv, code, text):
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.full((50, 60), 128, np.uint8))
    args = ["calibrate", str(img), "--square-mm", "10", *argv]
    assert main(args) == code
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1


def test_calibrate_without_boards_exits_1(tmp_path, capsys):
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"b{k}.png"), np.full((50, 60), 128, np.uint8))
    assert main(["calibrate", str(tmp_path), "--board", "9x6", "--square-mm", "10",
                 "--out", str(tmp_path / "c.yml")]) == 1
    assert "found in 0 of 3 images" in capsys.readouterr().err
    assert not (tmp_path / "c.yml").exists()
